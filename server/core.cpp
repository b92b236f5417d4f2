#include "server/core.h"

#include <fstream>
#include <nlohmann/json.hpp>

namespace hazmap::server {
namespace fs = std::filesystem;

Core::Core(const CoreOptions& options) : options_(options), dir_(options.data_dir) {}

Core::~Core() { Shutdown(); }

void Core::Shutdown() {
  if (jobs_) jobs_->Stop();
}

Result<std::unique_ptr<Core>> Core::Open(const CoreOptions& options) {
  std::unique_ptr<Core> core(new Core(options));
  HAZMAP_RETURN_IF_ERROR(core->dir_.Create());
  Result<std::unique_ptr<storage::Catalog>> catalog =
      storage::Catalog::Open(core->dir_.catalog().string());
  if (!catalog.ok()) return catalog.status();
  core->catalog_ = std::move(catalog).value();
  HAZMAP_RETURN_IF_ERROR(core->RecoverAfterCrash());
  Core* raw = core.get();
  const CoreOptions& o = core->options_;
  storage::Catalog& c = *core->catalog_;
  core->cache_ = std::make_unique<MapCache>(o, c, core->dir_);
  core->jobs_ = std::make_unique<JobQueue>(
      c, o.queue_capacity, o.workers,
      [raw](const storage::JobRecord& job, const pipeline::JobProgress& progress) {
        return raw->RunJob(job, progress);
      });
  core->uploads_ = std::make_unique<Uploads>(o, c, core->dir_, *core->jobs_);
  core->maps_ = std::make_unique<MapQueries>(o, c, core->dir_, *core->cache_);
  core->planning_ = std::make_unique<PlanningQueries>(o, c, *core->cache_, *core->maps_);
  core->hazards_ = std::make_unique<Hazards>(o, c, *core->cache_, *core->maps_);
  HAZMAP_RETURN_IF_ERROR(core->jobs_->Start());
  return core;
}

// A crash can leave: a commit half done (raw moved, catalog not written), an
// upload directory of a failed or committed upload, a deletion in trash/, a
// temporary grid file, a job marked running. Each is put back or removed.
Status Core::RecoverAfterCrash() {
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir_.trash(), ec)) {
    HAZMAP_RETURN_IF_ERROR(storage::RemoveAll(entry.path()));
  }
  for (const auto& entry : fs::directory_iterator(dir_.root() / "sessions", ec)) {
    const std::string id = entry.path().filename().string();
    if (catalog_->GetSession(id).ok()) {
      for (const auto& f : fs::directory_iterator(dir_.session_map(id), ec)) {
        if (f.path().filename().string().find(".tmp-") != std::string::npos) {
          HAZMAP_RETURN_IF_ERROR(storage::RemoveAll(f.path()));
        }
      }
      continue;
    }
    Result<storage::UploadRecord> upload = catalog_->GetUpload(id);
    if (upload.ok() && upload->state == "open" && fs::exists(dir_.session_raw(id)) &&
        !fs::exists(dir_.upload(id))) {
      HAZMAP_RETURN_IF_ERROR(storage::RenameDurable(dir_.session_raw(id), dir_.upload(id)));
    }
    HAZMAP_RETURN_IF_ERROR(storage::RemoveAll(entry.path()));
  }
  for (const auto& entry : fs::directory_iterator(dir_.root() / "uploads", ec)) {
    Result<storage::UploadRecord> upload = catalog_->GetUpload(entry.path().filename().string());
    if (!upload.ok() || upload->state != "open") {
      HAZMAP_RETURN_IF_ERROR(storage::RemoveAll(entry.path()));
    }
  }
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::JobRecord> running,
                          catalog_->ListJobs(storage::JobState::kRunning));
  for (storage::JobRecord job : running) {
    constexpr uint32_t kMaxAttempts = 3;
    if (job.attempts >= kMaxAttempts) {
      job.state = storage::JobState::kFailed;
      job.error = "interrupted " + std::to_string(job.attempts) +
                  " times by a server stop while running; not retried";
      job.message = "failed";
      HAZMAP_RETURN_IF_ERROR(
          catalog_->SetSessionState(job.session_id, storage::SessionState::kFailed));
    } else {
      job.state = storage::JobState::kQueued;
      job.message = "server stopped while running (attempt " + std::to_string(job.attempts) +
                    "); resumes from the start";
    }
    HAZMAP_RETURN_IF_ERROR(catalog_->UpdateJob(job));
  }
  return Status::Ok();
}

Status Core::RunJob(const storage::JobRecord& job, const pipeline::JobProgress& progress) {
  HAZMAP_ASSIGN_OR_RETURN(pipeline::ProcessOptions options,
                          pipeline::ProcessOptionsFromJson(job.options_json));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::FrameRecord> frames,
                          catalog_->ListFrames(job.session_id));
  Result<storage::MapRecord> map =
      pipeline::ProcessSession(dir_.session_raw(job.session_id), frames,
                               dir_.session_map(job.session_id), options, progress);
  if (!map.ok()) return map.status();
  map->session_id = job.session_id;
  cache_->Evict(job.session_id);
  Result<std::optional<pipeline::GasLayer>> gas =
      pipeline::ReadGasLayer(dir_.session_map(job.session_id));
  if (!gas.ok()) return gas.status();
  std::vector<gas::GasHotspot> hotspots;
  if (*gas)
    for (const pipeline::SpeciesLayer& s : (*gas)->species)
      hotspots.insert(hotspots.end(), s.hotspots.begin(), s.hotspots.end());
  HAZMAP_RETURN_IF_ERROR(catalog_->PutGasHotspots(job.session_id, hotspots));
  Result<std::optional<pipeline::LabelManifest>> labels =
      pipeline::ReadLabelManifest(dir_.session_map(job.session_id));
  if (!labels.ok()) return labels.status();
  HAZMAP_RETURN_IF_ERROR(catalog_->PutLabelInstances(
      job.session_id, *labels ? (*labels)->instances : std::vector<storage::InstanceRecord>{},
      *labels ? (*labels)->evidence : std::vector<std::vector<fusion::ImageEvidence>>{}));
  return catalog_->PutMap(*map);
}

Result<std::vector<SessionView>> Core::ListSessions(const std::string& ship) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::SessionRecord> sessions,
                          catalog_->ListSessions(ship));
  std::vector<SessionView> out;
  for (auto& s : sessions) {
    Result<SessionView> view = GetSession(s.id);
    if (view.ok()) out.push_back(std::move(view).value());
  }
  return out;
}

Result<SessionView> Core::GetSession(const std::string& session_id) {
  SessionView view;
  Result<storage::SessionRecord> s = catalog_->GetSession(session_id);
  if (!s.ok()) return s.status();
  view.session = std::move(s).value();
  Result<std::optional<storage::JobRecord>> job = catalog_->LatestJob(session_id);
  if (!job.ok()) return job.status();
  view.job = std::move(job).value();
  if (view.job) {
    Result<storage::JobRecord> live = jobs_->Get(view.job->id);
    if (live.ok()) view.job = std::move(live).value();
  }
  Result<std::optional<storage::MapRecord>> map = catalog_->GetMap(session_id);
  if (!map.ok()) return map.status();
  view.map = std::move(map).value();
  if (view.map) {
    std::ifstream manifest(dir_.session_map(session_id) / pipeline::kMapManifest);
    const nlohmann::json j = nlohmann::json::parse(manifest, nullptr, false);
    if (j.is_object() && j.contains("stages") && j["stages"].is_array())
      for (const auto& s : j["stages"])
        if (s.is_string()) view.map_stages.push_back(s.get<std::string>());
  }
  return view;
}

Status Core::DeleteSession(const std::string& session_id) {
  Result<storage::SessionRecord> s = catalog_->GetSession(session_id);
  if (!s.ok()) return s.status();
  jobs_->CancelSessionAndWait(session_id);
  cache_->Evict(session_id);
  HAZMAP_RETURN_IF_ERROR(catalog_->DeleteSession(session_id));
  const fs::path trash = dir_.trash() / (session_id + "-" + NewId());
  HAZMAP_RETURN_IF_ERROR(storage::RenameDurable(dir_.session(session_id), trash));
  return storage::RemoveAll(trash);
}

}  // namespace hazmap::server
