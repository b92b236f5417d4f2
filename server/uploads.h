// Uploads: a session's files arriving in resumable chunks, checked against
// their manifest, then committed (validated, moved into the session
// directory, registered with its job). No RPC.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "server/core_options.h"
#include "server/job_queue.h"
#include "storage/catalog.h"
#include "storage/files.h"

namespace hazmap::server {

struct UploadState {
  storage::UploadRecord record;
  std::vector<uint64_t> received_bytes;  // parallel to record.files
  bool resumed = false;
};

struct CommitResult {
  std::string session_id;
  std::string job_id;
};

class Uploads {
 public:
  Uploads(const CoreOptions& options, storage::Catalog& catalog, const storage::DataDir& dir,
          JobQueue& jobs);

  // The open upload with the same manifest (resumed), or a new one.
  Result<UploadState> StartUpload(const std::vector<storage::UploadFileRecord>& manifest);
  Result<UploadState> GetUploadStatus(const std::string& upload_id);
  // Appends bytes where the server's copy ends; a file that is complete is verified.
  Status WriteChunk(const std::string& upload_id, const std::string& path, uint64_t offset,
                    std::string_view data);
  Result<CommitResult> CommitUpload(const std::string& upload_id);

 private:
  std::shared_ptr<std::mutex> UploadLock(const std::string& upload_id);
  UploadState StateOf(storage::UploadRecord record, bool resumed) const;
  // Checks a file whose declared bytes have all arrived against its sha256 and
  // marks it complete; one that does not match is discarded, to be sent again.
  Status VerifyReceivedFile(const std::string& upload_id, const storage::UploadFileRecord& file);
  // Files whose bytes all arrived but were never verified (the server stopped
  // in between) are verified now, under the upload's lock.
  Status VerifyArrivedFiles(storage::UploadRecord& record);

  const CoreOptions& options_;
  storage::Catalog& catalog_;
  const storage::DataDir& dir_;
  JobQueue& jobs_;
  std::mutex start_upload_mu_;  // one StartUpload at a time: no duplicate open uploads
  std::mutex upload_locks_mu_;
  std::map<std::string, std::shared_ptr<std::mutex>> upload_locks_;
};

// 16 random hex characters: upload, session, job ids.
std::string NewId();

}  // namespace hazmap::server
