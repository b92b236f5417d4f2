// A bounded queue of processing jobs run by worker threads. Job state lives in
// the catalog; this class adds the live progress, cancellation and watchers.
// No RPC types.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "pipeline/process_session.h"
#include "storage/catalog.h"

namespace hazmap::server {

class JobQueue {
 public:
  // Runs one job; reports through `progress`; returns OK, Cancelled or an error.
  using Runner =
      std::function<Status(const storage::JobRecord& job, const pipeline::JobProgress& progress)>;
  using Watcher = std::function<void(const storage::JobRecord& job)>;

  JobQueue(storage::Catalog& catalog, size_t capacity, int workers, Runner runner);
  ~JobQueue();

  // Loads queued jobs from the catalog and starts the workers.
  Status Start();
  // Cancels running jobs, puts them back to 'queued' so a restart resumes them,
  // and joins the workers.
  void Stop();

  // RESOURCE_EXHAUSTED when `capacity` jobs are already waiting.
  Status CheckCapacity();
  Status Enqueue(const std::string& job_id);
  Result<storage::JobRecord> Get(const std::string& job_id);
  Result<storage::JobRecord> Cancel(const std::string& job_id);
  // Cancels every job of a session and waits until none of them runs.
  void CancelSessionAndWait(const std::string& session_id);

  // Calls `watcher` on every change of the job until Unwatch; never after
  // Unwatch has returned.
  uint64_t Watch(const std::string& job_id, Watcher watcher);
  void Unwatch(uint64_t token);

 private:
  void WorkerLoop();
  void Publish(const storage::JobRecord& job);

  storage::Catalog& catalog_;
  const size_t capacity_;
  const int workers_count_;
  Runner runner_;

  std::mutex mu_;
  std::condition_variable cv_;
  std::condition_variable idle_cv_;
  std::deque<std::string> queue_;
  std::map<std::string, storage::JobRecord> running_;  // live copies
  std::map<std::string, std::shared_ptr<std::atomic<bool>>> cancel_flags_;
  bool stopping_ = false;
  std::vector<std::thread> workers_;

  std::mutex watch_mu_;
  uint64_t next_token_ = 1;
  std::map<uint64_t, std::pair<std::string, Watcher>> watchers_;
};

}  // namespace hazmap::server
