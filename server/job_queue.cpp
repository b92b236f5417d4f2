#include "server/job_queue.h"

#include <algorithm>

#include "server/call_guard.h"

namespace hazmap::server {

JobQueue::JobQueue(storage::Catalog& catalog, size_t capacity, int workers, Runner runner)
    : catalog_(catalog),
      capacity_(capacity),
      workers_count_(std::max(1, workers)),
      runner_(std::move(runner)) {}

JobQueue::~JobQueue() { Stop(); }

Status JobQueue::Start() {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::JobRecord> queued,
                          catalog_.ListJobs(storage::JobState::kQueued));
  {
    std::lock_guard lock(mu_);
    for (const auto& job : queued) queue_.push_back(job.id);
  }
  for (int i = 0; i < workers_count_; ++i) workers_.emplace_back([this] { WorkerLoop(); });
  return Status::Ok();
}

void JobQueue::Stop() {
  {
    std::lock_guard lock(mu_);
    if (stopping_ && workers_.empty()) return;
    stopping_ = true;
    for (auto& [id, flag] : cancel_flags_) flag->store(true);
  }
  cv_.notify_all();
  for (std::thread& t : workers_) t.join();
  workers_.clear();
}

Status JobQueue::CheckCapacity() {
  std::lock_guard lock(mu_);
  if (queue_.size() >= capacity_) {
    return ResourceExhausted("the job queue is full (" + std::to_string(capacity_) +
                             " jobs waiting); commit again when jobs have finished");
  }
  return Status::Ok();
}

Status JobQueue::Enqueue(const std::string& job_id) {
  {
    std::lock_guard lock(mu_);
    queue_.push_back(job_id);
  }
  cv_.notify_one();
  return Status::Ok();
}

Result<storage::JobRecord> JobQueue::Get(const std::string& job_id) {
  {
    std::lock_guard lock(mu_);
    if (auto it = running_.find(job_id); it != running_.end()) return it->second;
  }
  return catalog_.GetJob(job_id);
}

Result<storage::JobRecord> JobQueue::Cancel(const std::string& job_id) {
  HAZMAP_ASSIGN_OR_RETURN(storage::JobRecord job, catalog_.GetJob(job_id));
  {
    std::lock_guard lock(mu_);
    if (auto it = cancel_flags_.find(job_id); it != cancel_flags_.end()) {
      it->second->store(true);  // the worker records the cancellation
      const auto live = running_.find(job_id);
      return live != running_.end() ? live->second : job;
    }
    if (job.state != storage::JobState::kQueued) return job;  // terminal already: nothing to do
    queue_.erase(std::remove(queue_.begin(), queue_.end(), job_id), queue_.end());
  }
  job.state = storage::JobState::kCancelled;
  job.message = "cancelled before it started";
  HAZMAP_RETURN_IF_ERROR(catalog_.UpdateJob(job));
  HAZMAP_RETURN_IF_ERROR(catalog_.SetSessionState(job.session_id, storage::SessionState::kFailed));
  Publish(job);
  return job;
}

void JobQueue::CancelSessionAndWait(const std::string& session_id) {
  std::unique_lock lock(mu_);
  for (auto it = queue_.begin(); it != queue_.end();) {
    Result<storage::JobRecord> job = catalog_.GetJob(*it);
    it = job.ok() && job->session_id == session_id ? queue_.erase(it) : std::next(it);
  }
  auto running_for_session = [&] {
    return std::any_of(running_.begin(), running_.end(),
                       [&](const auto& kv) { return kv.second.session_id == session_id; });
  };
  for (auto& [id, job] : running_) {
    if (job.session_id == session_id) cancel_flags_.at(id)->store(true);
  }
  idle_cv_.wait(lock, [&] { return !running_for_session(); });
}

uint64_t JobQueue::Watch(const std::string& job_id, Watcher watcher) {
  std::lock_guard lock(watch_mu_);
  const uint64_t token = next_token_++;
  watchers_[token] = {job_id, std::move(watcher)};
  return token;
}

void JobQueue::Unwatch(uint64_t token) {
  std::lock_guard lock(watch_mu_);
  watchers_.erase(token);
}

void JobQueue::Publish(const storage::JobRecord& job) {
  std::lock_guard lock(watch_mu_);
  for (auto& [token, entry] : watchers_) {
    if (entry.first == job.id) entry.second(job);
  }
}

void JobQueue::WorkerLoop() {
  while (true) {
    std::string id;
    std::shared_ptr<std::atomic<bool>> cancel;
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (stopping_) return;
      id = queue_.front();
      queue_.pop_front();
      cancel = std::make_shared<std::atomic<bool>>(false);
      cancel_flags_[id] = cancel;
    }
    Result<storage::JobRecord> loaded = catalog_.GetJob(id);
    if (!loaded.ok() || loaded->state != storage::JobState::kQueued) {
      std::lock_guard lock(mu_);
      cancel_flags_.erase(id);
      continue;
    }
    storage::JobRecord job = std::move(loaded).value();
    job.state = storage::JobState::kRunning;
    job.stage = "start";
    job.fraction = 0;
    job.message = job.attempts > 0 ? "resumed after an interruption" : "started";
    job.attempts += 1;
    (void)catalog_.UpdateJob(job);
    {
      std::lock_guard lock(mu_);
      running_[id] = job;
    }
    Publish(job);

    pipeline::JobProgress progress;
    progress.is_cancelled = [cancel] { return cancel->load(); };
    progress.report = [&](std::string_view stage, double fraction, std::string_view message) {
      {
        std::lock_guard lock(mu_);
        storage::JobRecord& live = running_[id];
        live.stage = std::string(stage);
        live.fraction = fraction;
        live.message = std::string(message);
        job = live;
      }
      (void)catalog_.UpdateJob(job);
      Publish(job);
    };
    const Status result = StatusOfCall([&] { return runner_(job, progress); });

    bool requeue = false;
    {
      std::lock_guard lock(mu_);
      job = running_[id];
      // A shutdown interrupts the job: leave it queued so the next start resumes it.
      requeue = stopping_ && result.code() == StatusCode::kCancelled;
    }
    if (result.ok()) {
      job.state = storage::JobState::kSucceeded;
      job.fraction = 1.0;
      job.error.clear();
    } else if (requeue) {
      job.state = storage::JobState::kQueued;
      job.message = "interrupted by server shutdown; resumes on restart";
    } else if (result.code() == StatusCode::kCancelled) {
      job.state = storage::JobState::kCancelled;
      job.message = result.message();
    } else {
      job.state = storage::JobState::kFailed;
      job.error = result.ToString();
      job.message = "failed";
    }
    (void)catalog_.UpdateJob(job);
    (void)catalog_.SetSessionState(job.session_id, job.state == storage::JobState::kSucceeded
                                                       ? storage::SessionState::kReady
                                                   : job.state == storage::JobState::kQueued
                                                       ? storage::SessionState::kProcessing
                                                       : storage::SessionState::kFailed);
    {
      std::lock_guard lock(mu_);
      running_.erase(id);
      cancel_flags_.erase(id);
    }
    idle_cv_.notify_all();
    Publish(job);
  }
}

}  // namespace hazmap::server
