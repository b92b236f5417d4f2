#include "server/uploads.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <random>
#include <set>

#include "ingest/session.h"
#include "ingest/sha256.h"
#include "pipeline/process_options.h"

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

Uploads::Uploads(const CoreOptions& options, storage::Catalog& catalog, const storage::DataDir& dir,
                 JobQueue& jobs)
    : options_(options), catalog_(catalog), dir_(dir), jobs_(jobs) {}

std::shared_ptr<std::mutex> Uploads::UploadLock(const std::string& upload_id) {
  std::lock_guard lock(upload_locks_mu_);
  auto& m = upload_locks_[upload_id];
  if (!m) m = std::make_shared<std::mutex>();
  return m;
}

UploadState Uploads::StateOf(storage::UploadRecord record, bool resumed) const {
  UploadState state;
  for (const auto& f : record.files) {
    state.received_bytes.push_back(f.complete ? f.size_bytes
                                              : FileSizeOr0(dir_.upload(record.id) / f.path));
  }
  state.record = std::move(record);
  state.resumed = resumed;
  return state;
}

Result<UploadState> Uploads::StartUpload(const std::vector<storage::UploadFileRecord>& manifest) {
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
                          catalog_.FindOpenUpload(digest));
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
  HAZMAP_RETURN_IF_ERROR(catalog_.CreateUpload(record));
  for (auto& f : record.files) {
    if (f.size_bytes != 0) continue;
    HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(dir_.upload(record.id) / f.path, ""));
    HAZMAP_RETURN_IF_ERROR(catalog_.SetUploadFileComplete(record.id, f.path, true));
    f.complete = true;
  }
  return StateOf(std::move(record), /*resumed=*/false);
}

Result<UploadState> Uploads::GetUploadStatus(const std::string& upload_id) {
  Result<storage::UploadRecord> record = catalog_.GetUpload(upload_id);
  if (!record.ok()) return record.status();
  if (record->state == "open") HAZMAP_RETURN_IF_ERROR(VerifyArrivedFiles(*record));
  return StateOf(std::move(record).value(), false);
}

Status Uploads::WriteChunk(const std::string& upload_id, const std::string& path, uint64_t offset,
                           std::string_view data) {
  HAZMAP_RETURN_IF_ERROR(ingest::ValidateRelativePath(path));
  auto mu = UploadLock(upload_id);
  std::lock_guard lock(*mu);
  Result<std::pair<std::string, storage::UploadFileRecord>> found =
      catalog_.GetUploadFile(upload_id, path);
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

Status Uploads::VerifyReceivedFile(const std::string& upload_id,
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
  return catalog_.SetUploadFileComplete(upload_id, file.path, true);
}

Status Uploads::VerifyArrivedFiles(storage::UploadRecord& record) {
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

Result<CommitResult> Uploads::CommitUpload(const std::string& upload_id) {
  auto mu = UploadLock(upload_id);
  std::lock_guard lock(*mu);
  HAZMAP_ASSIGN_OR_RETURN(storage::UploadRecord upload, catalog_.GetUpload(upload_id));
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
  HAZMAP_RETURN_IF_ERROR(jobs_.CheckCapacity());

  ingest::ValidateOptions validate;
  for (const auto& f : upload.files) validate.known_sha256[f.path] = f.sha256;
  Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(dir_.upload(upload_id), validate);
  if (!info.ok()) {
    const std::string error = "session validation failed: " + info.status().message();
    HAZMAP_RETURN_IF_ERROR(catalog_.FailUpload(upload_id, error));
    HAZMAP_RETURN_IF_ERROR(storage::RemoveAll(dir_.upload(upload_id)));
    return InvalidArgument(error + " (the upload was discarded; fix the session and upload again)");
  }

  storage::SessionRecord session;
  session.id = upload_id;
  session.ship = info->manifest.ship;
  session.name = info->manifest.session;
  session.rig = info->manifest.rig;
  session.started = info->manifest.started;
  session.state = storage::SessionState::kProcessing;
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
  if (Status s = catalog_.CommitSession(session, frames, job); !s.ok()) {
    (void)storage::RenameDurable(dir_.session_raw(session.id), dir_.upload(upload_id));
    (void)storage::RemoveAll(dir_.session(session.id));
    return s;
  }
  HAZMAP_RETURN_IF_ERROR(jobs_.Enqueue(job.id));
  return CommitResult{session.id, job.id};
}

}  // namespace hazmap::server
