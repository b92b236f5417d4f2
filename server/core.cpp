#include "server/core.h"

#include <cmath>

#include <fstream>
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <random>
#include <set>

#include "ingest/session.h"
#include "ingest/sha256.h"

namespace hazmap::server {
namespace {

namespace fs = std::filesystem;

uint64_t FileSizeOr0(const fs::path& p) {
  std::error_code ec;
  const uint64_t n = fs::file_size(p, ec);
  return ec ? 0 : n;
}

Status AppendToFile(const fs::path& path, std::string_view data) {
  std::error_code ec;
  fs::create_directories(path.parent_path(), ec);
  if (ec) return Internal("create " + path.parent_path().string() + ": " + ec.message());
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) return Internal("open " + path.string() + ": " + std::strerror(errno));
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const Status s = Internal("write " + path.string() + ": " + std::strerror(errno));
      ::close(fd);
      return s;
    }
    done += static_cast<size_t>(n);
  }
  ::close(fd);
  return Status::Ok();
}

std::string ManifestDigest(std::vector<storage::UploadFileRecord> files) {
  std::sort(files.begin(), files.end(),
            [](const auto& a, const auto& b) { return a.path < b.path; });
  ingest::Sha256 h;
  for (const auto& f : files) {
    h.Update(f.path + '\t' + std::to_string(f.size_bytes) + '\t' + f.sha256 + '\n');
  }
  return h.HexDigest();
}

}  // namespace

std::string NewId() {
  thread_local std::mt19937_64 rng{std::random_device{}()};
  static const char* kHex = "0123456789abcdef";
  std::string id(16, '0');
  uint64_t v = rng();
  for (char& c : id) c = kHex[v & 15], v >>= 4;
  return id;
}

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
  core->jobs_ = std::make_unique<JobQueue>(
      *core->catalog_, options.queue_capacity, options.workers,
      [raw](const storage::JobRecord& job, const pipeline::JobProgress& progress) {
        return raw->RunJob(job, progress);
      });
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
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::JobRecord> running, catalog_->ListJobs("running"));
  for (storage::JobRecord job : running) {
    constexpr uint32_t kMaxAttempts = 3;
    if (job.attempts >= kMaxAttempts) {
      job.state = "failed";
      job.error = "interrupted " + std::to_string(job.attempts) +
                  " times by a server stop while running; not retried";
      job.message = "failed";
      HAZMAP_RETURN_IF_ERROR(catalog_->SetSessionState(job.session_id, "failed"));
    } else {
      job.state = "queued";
      job.message = "server stopped while running (attempt " + std::to_string(job.attempts) +
                    "); resumes from the start";
    }
    HAZMAP_RETURN_IF_ERROR(catalog_->UpdateJob(job));
  }
  return Status::Ok();
}

std::shared_ptr<std::mutex> Core::UploadLock(const std::string& upload_id) {
  std::lock_guard lock(upload_locks_mu_);
  auto& m = upload_locks_[upload_id];
  if (!m) m = std::make_shared<std::mutex>();
  return m;
}

UploadState Core::StateOf(storage::UploadRecord record, bool resumed) const {
  UploadState state;
  for (const auto& f : record.files) {
    state.received_bytes.push_back(f.complete ? f.size_bytes
                                              : FileSizeOr0(dir_.upload(record.id) / f.path));
  }
  state.record = std::move(record);
  state.resumed = resumed;
  return state;
}

Result<UploadState> Core::StartUpload(const std::vector<storage::UploadFileRecord>& manifest) {
  if (manifest.empty()) return InvalidArgument("the upload manifest lists no files");
  if (manifest.size() > options_.max_manifest_files) {
    return ResourceExhausted("the manifest lists " + std::to_string(manifest.size()) +
                             " files; the server accepts at most " +
                             std::to_string(options_.max_manifest_files));
  }
  std::set<std::string> paths;
  uint64_t total = 0;
  for (const auto& f : manifest) {
    HAZMAP_RETURN_IF_ERROR(ingest::ValidateRelativePath(f.path));
    if (!ingest::IsSha256Hex(f.sha256)) {
      return InvalidArgument(f.path + ": sha256 must be 64 lower-case hex characters");
    }
    if (!paths.insert(f.path).second) return InvalidArgument(f.path + ": listed twice");
    total += f.size_bytes;
  }
  if (!paths.count("session.json")) return InvalidArgument("the manifest has no session.json");
  if (total > options_.max_upload_bytes) {
    return ResourceExhausted("the session has " + std::to_string(total) +
                             " bytes; the server accepts at most " +
                             std::to_string(options_.max_upload_bytes) + " per upload");
  }
  const std::string digest = ManifestDigest(manifest);
  std::lock_guard lock(start_upload_mu_);
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::UploadRecord> existing,
                          catalog_->FindOpenUpload(digest));
  if (existing) {
    HAZMAP_RETURN_IF_ERROR(VerifyArrivedFiles(*existing));
    return StateOf(std::move(*existing), /*resumed=*/true);
  }

  storage::UploadRecord record;
  record.id = NewId();
  record.manifest_sha256 = digest;
  record.files = manifest;
  const std::string empty_sha = ingest::Sha256Hex("");
  for (auto& f : record.files) {
    if (f.size_bytes == 0 && f.sha256 != empty_sha) {
      return InvalidArgument(f.path + ": size 0 but the sha256 is not that of an empty file");
    }
  }
  std::error_code ec;
  fs::create_directories(dir_.upload(record.id), ec);
  if (ec) return Internal("create upload directory: " + ec.message());
  HAZMAP_RETURN_IF_ERROR(catalog_->CreateUpload(record));
  for (auto& f : record.files) {
    if (f.size_bytes != 0) continue;
    HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(dir_.upload(record.id) / f.path, ""));
    HAZMAP_RETURN_IF_ERROR(catalog_->SetUploadFileComplete(record.id, f.path, true));
    f.complete = true;
  }
  return StateOf(std::move(record), /*resumed=*/false);
}

Result<UploadState> Core::GetUploadStatus(const std::string& upload_id) {
  Result<storage::UploadRecord> record = catalog_->GetUpload(upload_id);
  if (!record.ok()) return record.status();
  if (record->state == "open") HAZMAP_RETURN_IF_ERROR(VerifyArrivedFiles(*record));
  return StateOf(std::move(record).value(), false);
}

Status Core::WriteChunk(const std::string& upload_id, const std::string& path, uint64_t offset,
                        std::string_view data) {
  HAZMAP_RETURN_IF_ERROR(ingest::ValidateRelativePath(path));
  auto mu = UploadLock(upload_id);
  std::lock_guard lock(*mu);
  Result<std::pair<std::string, storage::UploadFileRecord>> found =
      catalog_->GetUploadFile(upload_id, path);
  if (!found.ok()) return found.status();
  const auto& [state, record] = *found;
  if (state != "open") {
    return FailedPrecondition("upload " + upload_id + " is " + state + ", not open");
  }
  const storage::UploadFileRecord* file = &record;
  if (file->complete) return FailedPrecondition(path + ": already received and verified");
  const fs::path target = dir_.upload(upload_id) / path;
  const uint64_t received = FileSizeOr0(target);
  if (offset != received) {
    return FailedPrecondition(path + ": chunk at offset " + std::to_string(offset) +
                              " but the server holds " + std::to_string(received) +
                              " bytes; resume from there (GetUploadStatus)");
  }
  if (offset + data.size() > file->size_bytes) {
    return OutOfRange(path + ": chunk ends at byte " + std::to_string(offset + data.size()) +
                      ", past the declared size " + std::to_string(file->size_bytes));
  }
  HAZMAP_RETURN_IF_ERROR(AppendToFile(target, data));
  if (offset + data.size() < file->size_bytes) return Status::Ok();

  return VerifyReceivedFile(upload_id, *file);
}

Status Core::VerifyReceivedFile(const std::string& upload_id,
                                const storage::UploadFileRecord& file) {
  const fs::path target = dir_.upload(upload_id) / file.path;
  HAZMAP_RETURN_IF_ERROR(storage::FsyncPath(target));
  HAZMAP_ASSIGN_OR_RETURN(std::string sha, ingest::Sha256File(target));
  if (sha != file.sha256) {
    std::error_code ec;
    fs::remove(target, ec);
    return InvalidArgument(file.path + ": sha256 of the received bytes is " + sha +
                           " but the manifest says " + file.sha256 +
                           "; the file was discarded, send it again");
  }
  return catalog_->SetUploadFileComplete(upload_id, file.path, true);
}

Status Core::VerifyArrivedFiles(storage::UploadRecord& record) {
  auto mu = UploadLock(record.id);
  std::lock_guard lock(*mu);
  for (storage::UploadFileRecord& f : record.files) {
    if (f.complete || f.size_bytes == 0 ||
        FileSizeOr0(dir_.upload(record.id) / f.path) != f.size_bytes)
      continue;
    const Status verified = VerifyReceivedFile(record.id, f);
    f.complete = verified.ok();
    // A mismatch discarded the file: it is simply missing again.
    if (!verified.ok() && verified.code() != StatusCode::kInvalidArgument) return verified;
  }
  return Status::Ok();
}

Result<CommitResult> Core::CommitUpload(const std::string& upload_id) {
  auto mu = UploadLock(upload_id);
  std::lock_guard lock(*mu);
  HAZMAP_ASSIGN_OR_RETURN(storage::UploadRecord upload, catalog_->GetUpload(upload_id));
  if (upload.state == "committed") {
    return FailedPrecondition("upload " + upload_id + " is already committed as session " +
                              upload_id);
  }
  if (upload.state == "failed") {
    return FailedPrecondition("upload " + upload_id + " failed: " + upload.error);
  }
  size_t missing = 0;
  std::string first_missing;
  for (const auto& f : upload.files) {
    if (f.complete) continue;
    if (missing++ == 0) {
      first_missing = f.path + " has " +
                      std::to_string(FileSizeOr0(dir_.upload(upload_id) / f.path)) + " of " +
                      std::to_string(f.size_bytes) + " bytes";
    }
  }
  if (missing > 0) {
    return FailedPrecondition("upload " + upload_id + " is incomplete: " + std::to_string(missing) +
                              " of " + std::to_string(upload.files.size()) +
                              " files are missing bytes (first: " + first_missing + ")");
  }
  HAZMAP_RETURN_IF_ERROR(jobs_->CheckCapacity());

  ingest::ValidateOptions validate;
  for (const auto& f : upload.files) validate.known_sha256[f.path] = f.sha256;
  Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(dir_.upload(upload_id), validate);
  if (!info.ok()) {
    const std::string error = "session validation failed: " + info.status().message();
    HAZMAP_RETURN_IF_ERROR(catalog_->FailUpload(upload_id, error));
    HAZMAP_RETURN_IF_ERROR(storage::RemoveAll(dir_.upload(upload_id)));
    return InvalidArgument(error + " (the upload was discarded; fix the session and upload again)");
  }

  storage::SessionRecord session;
  session.id = upload_id;
  session.ship = info->manifest.ship;
  session.name = info->manifest.session;
  session.rig = info->manifest.rig;
  session.started = info->manifest.started;
  session.state = "processing";
  session.frame_count = static_cast<uint32_t>(info->frame_paths.size());
  session.raw_bytes = info->raw_bytes;
  session.upload_id = upload_id;
  std::vector<storage::FrameRecord> frames;
  for (size_t i = 0; i < info->frame_paths.size(); ++i) {
    frames.push_back({static_cast<uint32_t>(i), info->frame_paths[i], info->trajectory[i]});
  }
  storage::JobRecord job;
  job.id = NewId();
  job.kind = "process";
  job.options_json = pipeline::ProcessOptionsToJson(options_.process);

  std::error_code ec;
  fs::create_directories(dir_.session(session.id), ec);
  if (ec) return Internal("create session directory: " + ec.message());
  HAZMAP_RETURN_IF_ERROR(
      storage::RenameDurable(dir_.upload(upload_id), dir_.session_raw(session.id)));
  if (Status s = catalog_->CommitSession(session, frames, job); !s.ok()) {
    (void)storage::RenameDurable(dir_.session_raw(session.id), dir_.upload(upload_id));
    (void)storage::RemoveAll(dir_.session(session.id));
    return s;
  }
  HAZMAP_RETURN_IF_ERROR(jobs_->Enqueue(job.id));
  return CommitResult{session.id, job.id};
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
  EvictMap(job.session_id);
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
  EvictMap(session_id);
  HAZMAP_RETURN_IF_ERROR(catalog_->DeleteSession(session_id));
  const fs::path trash = dir_.trash() / (session_id + "-" + NewId());
  HAZMAP_RETURN_IF_ERROR(storage::RenameDurable(dir_.session(session_id), trash));
  return storage::RemoveAll(trash);
}

Result<std::shared_ptr<const storage::PointGrid>> Core::OpenMap(
    const storage::SessionRecord& session) {
  const std::string& session_id = session.id;
  {
    std::lock_guard lock(maps_mu_);
    if (auto hit = LruFind(maps_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::MapRecord> record, catalog_->GetMap(session_id));
  if (!record) {
    return FailedPrecondition("session " + session_id + " has no map yet (state " + session.state +
                              "); wait for its job with 'hazmap jobs watch'");
  }
  Result<std::shared_ptr<const storage::PointGrid>> grid =
      storage::PointGrid::Open(dir_.session(session_id) / record->file);
  if (!grid.ok()) return grid.status();
  std::lock_guard lock(maps_mu_);
  LruPut(maps_, session_id, *grid, options_.map_cache_size);
  return *grid;
}

void Core::EvictMap(const std::string& session_id) {
  std::lock_guard lock(maps_mu_);
  maps_.remove_if([&](const auto& e) { return e.first == session_id; });
  gas_.remove_if([&](const auto& e) { return e.first == session_id; });
  structure_.remove_if([&](const auto& e) { return e.first == session_id; });
  decks_.remove_if([&](const auto& e) { return e.first.rfind(session_id + "/", 0) == 0; });
  labels_.remove_if([&](const auto& e) { return e.first == session_id; });
}

Result<std::shared_ptr<const pipeline::GasLayer>> Core::OpenGas(const std::string& session_id) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_->GetSession(session_id));
  {
    std::lock_guard lock(maps_mu_);
    if (auto hit = LruFind(gas_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::MapRecord> record, catalog_->GetMap(session_id));
  if (!record)
    return FailedPrecondition("session " + session_id + " has no map yet (state " + session.state +
                              "); wait for its job with 'hazmap jobs watch'");
  Result<std::optional<pipeline::GasLayer>> layer =
      pipeline::ReadGasLayer(dir_.session_map(session_id));
  if (!layer.ok()) return layer.status();
  if (!*layer)
    return FailedPrecondition("session " + session_id +
                              " has no gas layer: its upload had no gas.csv, or it was "
                              "processed with gas mapping off");
  auto shared = std::make_shared<const pipeline::GasLayer>(std::move(**layer));
  std::lock_guard lock(maps_mu_);
  LruPut(gas_, session_id, shared, options_.map_cache_size);
  return shared;
}

Result<std::vector<const pipeline::SpeciesLayer*>> Core::SelectSpecies(
    const pipeline::GasLayer& layer, const std::string& session_id,
    const std::vector<std::string>& names) const {
  std::vector<const pipeline::SpeciesLayer*> out;
  if (names.empty())
    for (const pipeline::SpeciesLayer& s : layer.species) out.push_back(&s);
  for (const std::string& name : names) {
    const pipeline::SpeciesLayer* s = layer.Find(name);
    if (!s) {
      std::string known;
      for (const pipeline::SpeciesLayer& k : layer.species)
        known += (known.empty() ? "" : ", ") + k.name;
      return NotFound("session " + session_id + " has no gas species '" + name +
                      "'; it has: " + (known.empty() ? "none" : known));
    }
    out.push_back(s);
  }
  return out;
}

Result<GasQuery> Core::GasHotspots(const std::string& session_id, const std::string& species,
                                   std::optional<double> threshold,
                                   std::optional<double> min_volume_m3) {
  if (threshold && !std::isfinite(*threshold))
    return InvalidArgument("threshold must be a finite concentration");
  if (min_volume_m3 && !(*min_volume_m3 >= 0)) return InvalidArgument("min_volume_m3 must be >= 0");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const pipeline::GasLayer> layer, OpenGas(session_id));
  GasQuery q;
  q.layer = layer;
  HAZMAP_ASSIGN_OR_RETURN(
      std::vector<const pipeline::SpeciesLayer*> chosen,
      SelectSpecies(*q.layer, session_id,
                    species.empty() ? std::vector<std::string>{} : std::vector{species}));
  q.species = chosen;
  if (!threshold && !min_volume_m3) {
    HAZMAP_ASSIGN_OR_RETURN(std::vector<gas::GasHotspot> rows,
                            catalog_->ListGasHotspots(session_id, ""));
    for (const pipeline::SpeciesLayer* s : q.species)
      for (const gas::GasHotspot& h : rows)
        if (h.species == s->name) q.hotspots.push_back(h);
    return q;
  }
  gas::HotspotOptions o = q.layer->options.hotspots;
  if (threshold) o.threshold = *threshold;
  if (min_volume_m3) o.min_volume_m3 = *min_volume_m3;
  for (const pipeline::SpeciesLayer* s : q.species) {
    Result<std::vector<gas::GasHotspot>> found =
        gas::FindHotspots(s->map, q.layer->inlet_world_m, s->value,
                          q.layer->walls.size() ? &q.layer->walls : nullptr, o);
    if (!found.ok()) return found.status();
    q.hotspots.insert(q.hotspots.end(), found->begin(), found->end());
  }
  return q;
}

Result<std::vector<GasSamples>> Core::SampleGas(const std::string& session_id,
                                                const std::vector<std::string>& species,
                                                const std::vector<Eigen::Vector3d>& points) {
  if (points.size() > options_.max_gas_samples)
    return ResourceExhausted(std::to_string(points.size()) +
                             " points in one SampleGas call; the "
                             "server's limit is " +
                             std::to_string(options_.max_gas_samples));
  for (size_t i = 0; i < points.size(); ++i)
    if (!points[i].allFinite())
      return InvalidArgument("point " + std::to_string(i) + " is not finite");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const pipeline::GasLayer> layer, OpenGas(session_id));
  Result<std::vector<const pipeline::SpeciesLayer*>> chosen =
      SelectSpecies(*layer, session_id, species);
  if (!chosen.ok()) return chosen.status();
  std::vector<GasSamples> out;
  for (const pipeline::SpeciesLayer* s : *chosen) {
    const gas::GasMapSampler sampler(s->map);
    GasSamples g{s->name, s->unit, {}, {}, {}};
    for (const Eigen::Vector3d& p : points) {
      const gas::GasMapSampler::Sample v = sampler.At(p);
      g.mean.push_back(v.mean);
      g.variance.push_back(v.variance);
      g.confidence.push_back(v.confidence);
    }
    out.push_back(std::move(g));
  }
  return out;
}

Result<PointsQuery> Core::PreparePointsQuery(const std::string& session_id, const Region& region,
                                             uint64_t client_max_points) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_->GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, OpenMap(session));
  PointsQuery q;
  q.grid = grid;
  q.total_points = q.grid->CountInRegion(region);
  const uint64_t limit = options_.max_result_points;
  const bool client_binds = client_max_points != 0 && client_max_points <= limit;
  if (!client_binds && q.total_points > limit) {
    return ResourceExhausted("the region holds " + std::to_string(q.total_points) +
                             " points, more than the server's limit of " + std::to_string(limit) +
                             "; narrow the box or set max_points");
  }
  q.send_points = client_binds ? std::min(q.total_points, client_max_points) : q.total_points;
  q.truncated = q.send_points < q.total_points;
  return q;
}

Result<VisibleQuery> Core::PrepareVisibleQuery(const std::string& session_id,
                                               const pipeline::PoseSelector& pose,
                                               double max_range_m) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_->GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, OpenMap(session));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::FrameRecord> frames,
                          catalog_->ListFrames(session_id));
  Result<pipeline::PoseVolume> volume = pipeline::LoadPoseVolume(
      dir_.session_raw(session_id), frames, dir_.session_map(session_id), pose, max_range_m);
  if (!volume.ok()) return volume.status();
  return VisibleQuery{grid, std::move(volume).value()};
}

Result<std::shared_ptr<const LabelLayerView>> Core::OpenLabels(const std::string& session_id) {
  {
    std::lock_guard lock(maps_mu_);
    if (auto hit = LruFind(labels_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_->GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::MapRecord> record, catalog_->GetMap(session_id));
  if (!record)
    return FailedPrecondition("session " + session_id + " has no map yet (state " + session.state +
                              "); wait for its job with 'hazmap jobs watch'");
  const std::filesystem::path map_dir = dir_.session_map(session_id);
  HAZMAP_ASSIGN_OR_RETURN(std::optional<pipeline::LabelManifest> manifest,
                          pipeline::ReadLabelManifest(map_dir));
  if (!manifest)
    return FailedPrecondition("session " + session_id +
                              " has no label layer: its upload had no camera images, or it was "
                              "processed with fusion off");
  Result<fusion::LabelMap> map = pipeline::ReadLabelGridsOf(map_dir);
  if (!map.ok()) return map.status();
  auto view = std::make_shared<LabelLayerView>();
  view->classes = manifest->classes;
  view->totals = pipeline::SummariseClasses(*map);
  view->index = std::make_shared<const fusion::LabelIndex>(
      std::make_shared<const fusion::LabelMap>(std::move(map).value()));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::FrameRecord> frames,
                          catalog_->ListFrames(session_id));
  Result<pipeline::SessionCameras> cameras =
      pipeline::LoadSessionCameras(dir_.session_raw(session_id), frames, map_dir);
  if (cameras.ok())
    view->cameras = std::move(cameras).value();
  else
    view->cameras_status = cameras.status();
  std::shared_ptr<const LabelLayerView> shared = std::move(view);
  std::lock_guard lock(maps_mu_);
  LruPut(labels_, session_id, shared, options_.map_cache_size);
  return shared;
}

Result<uint16_t> Core::ResolveClass(const LabelLayerView& layer, const std::string& name) const {
  for (const ingest::SurfaceClass& c : layer.classes)
    if (c.name == name || std::to_string(c.id) == name) return c.id;
  for (const pipeline::ClassTotals& t : layer.totals)
    if (std::to_string(t.label) == name) return t.label;
  std::string known;
  for (const ingest::SurfaceClass& c : layer.classes) known += (known.empty() ? "" : ", ") + c.name;
  return NotFound("class '" + name + "' is not in the session's classes (" +
                  (known.empty() ? std::string("none named") : known) + ")");
}

Result<LabelsAnswer> Core::LabelsInRegion(const std::string& session_id, const Region& region,
                                          const std::vector<std::string>& classes,
                                          uint64_t max_voxels) {
  Result<std::shared_ptr<const LabelLayerView>> layer = OpenLabels(session_id);
  if (!layer.ok()) return layer.status();
  if (max_voxels > options_.max_label_voxels)
    return ResourceExhausted("max_voxels " + std::to_string(max_voxels) +
                             " is over the server's limit of " +
                             std::to_string(options_.max_label_voxels) + "; ask for fewer");
  fusion::LabelQueryOptions o;
  o.max_voxels = max_voxels;
  for (const std::string& name : classes) {
    HAZMAP_ASSIGN_OR_RETURN(uint16_t id, ResolveClass(**layer, name));
    o.classes.push_back(id);
  }
  LabelsAnswer out;
  out.result = (*layer)->index->Query(region, o);
  out.layer = std::move(layer).value();
  return out;
}

Result<std::shared_ptr<const LabelLayerView>> Core::ClassSummary(const std::string& session_id) {
  return OpenLabels(session_id);
}

Result<EvidenceAnswer> Core::Evidence(const std::string& session_id, const EvidenceTarget& target,
                                      size_t max_images) {
  if (int(target.instance.has_value()) + int(target.point_m.has_value()) +
          int(target.region.has_value()) !=
      1)
    return InvalidArgument("evidence needs exactly one target: an instance, a point or a region");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const LabelLayerView> layer, OpenLabels(session_id));
  EvidenceAnswer out;
  out.layer = layer;
  const fusion::LabelMap& map = layer->index->map();
  if (target.instance) {
    if (*target.instance == 0 || *target.instance > map.instances.size())
      return NotFound("instance " + std::to_string(*target.instance) + " does not exist: session " +
                      session_id + " has instances 1.." + std::to_string(map.instances.size()));
    out.instances.push_back(*target.instance);
    out.target_voxels = map.instances[*target.instance - 1].voxels;
    Result<std::vector<fusion::ImageEvidence>> rows =
        catalog_->ListInstanceEvidence(session_id, *target.instance);
    if (!rows.ok()) return rows.status();
    out.images = std::move(rows).value();
    if (out.images.size() > max_images) out.images.resize(max_images);
    return out;
  }
  std::optional<Region> region = target.region;
  if (target.point_m) {
    if (!target.point_m->allFinite()) return InvalidArgument("point_m must be finite");
    if (!(target.radius_m > 0 && target.radius_m <= 10))
      return InvalidArgument("radius_m must be in (0, 10] m");
    const Eigen::Vector3d r = Eigen::Vector3d::Constant(target.radius_m);
    HAZMAP_ASSIGN_OR_RETURN(Region around,
                            Region::FromAxisAligned({*target.point_m - r, *target.point_m + r}));
    region = around;
  }
  fusion::LabelQueryOptions o;
  o.max_voxels = options_.max_evidence_voxels;
  const fusion::LabelQueryResult q = layer->index->Query(*region, o);
  for (const fusion::LabelCount& c : q.instances)
    if (c.instance != 0) out.instances.push_back(c.instance);
  std::sort(out.instances.begin(), out.instances.end());
  out.instances.erase(std::unique(out.instances.begin(), out.instances.end()), out.instances.end());
  std::vector<uint32_t> selection;
  for (uint32_t v : q.voxels)
    if (!target.point_m || (map.Center(map.voxels[v]) - *target.point_m).norm() <= target.radius_m)
      selection.push_back(v);
  out.target_voxels = selection.size();
  if (selection.empty()) return out;
  if (!layer->cameras)
    return FailedPrecondition("the session's images cannot be placed: " +
                              layer->cameras_status.message());
  pipeline::EvidenceOptions eo;
  eo.max_images = max_images;
  HAZMAP_ASSIGN_OR_RETURN(std::vector<std::vector<fusion::ImageEvidence>> images,
                          pipeline::CollectEvidence(dir_.session_raw(session_id), *layer->cameras,
                                                    map, {selection}, eo, {}));
  out.images = std::move(images[0]);
  return out;
}

}  // namespace hazmap::server
