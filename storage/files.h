// Durable file operations: every file hazmap writes goes to a temporary name,
// is fsynced, and is renamed into place, so a crash leaves the old or the new
// state, never a torn file.
#pragma once

#include <filesystem>
#include <functional>
#include <string_view>

#include "processing/core/status.h"

namespace hazmap::storage {

namespace fs = std::filesystem;

Status FsyncPath(const fs::path& path);                          // a file or a directory
Status RenameDurable(const fs::path& from, const fs::path& to);  // rename + fsync parents
Status WriteFileAtomic(const fs::path& path, std::string_view bytes);
// Lets `write` produce the file at a temporary path, then fsyncs and renames it
// to `path`. The temporary file is removed if `write` fails.
Status WriteFileAtomicWith(const fs::path& path,
                           const std::function<Status(const fs::path& tmp)>& write);
Status RemoveAll(const fs::path& path);

// The data directory's layout:
//   DATA_DIR/catalog.sqlite
//   DATA_DIR/uploads/<upload_id>/<relative path>      files being received
//   DATA_DIR/sessions/<session_id>/raw/               immutable once committed
//   DATA_DIR/sessions/<session_id>/map/*.vdb          processing results
//   DATA_DIR/trash/                                   deletions in progress
class DataDir {
 public:
  explicit DataDir(fs::path root) : root_(std::move(root)) {}
  // Creates the directories above if missing.
  Status Create() const;

  const fs::path& root() const { return root_; }
  fs::path catalog() const { return root_ / "catalog.sqlite"; }
  fs::path upload(std::string_view id) const { return root_ / "uploads" / id; }
  fs::path session(std::string_view id) const { return root_ / "sessions" / id; }
  fs::path session_raw(std::string_view id) const { return session(id) / "raw"; }
  fs::path session_map(std::string_view id) const { return session(id) / "map"; }
  fs::path trash() const { return root_ / "trash"; }

 private:
  fs::path root_;
};

}  // namespace hazmap::storage
