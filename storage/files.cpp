#include "storage/files.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <random>
#include <string>

namespace hazmap::storage {
namespace {

Status Errno(std::string what, const fs::path& path) {
  return Internal(what + " " + path.string() + ": " + std::strerror(errno));
}

fs::path ParentOf(const fs::path& path) {
  return path.has_parent_path() ? path.parent_path() : fs::path(".");
}

fs::path TempSibling(const fs::path& path) {
  thread_local std::mt19937_64 rng{std::random_device{}()};
  return path.parent_path() / ("." + path.filename().string() + ".tmp-" + std::to_string(rng()));
}

}  // namespace

Status FsyncPath(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return Errno("open for fsync", path);
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return Errno("fsync", path);
  return Status::Ok();
}

Status RenameDurable(const fs::path& from, const fs::path& to) {
  if (::rename(from.c_str(), to.c_str()) != 0) return Errno("rename to " + to.string(), from);
  HAZMAP_RETURN_IF_ERROR(FsyncPath(ParentOf(to)));
  if (ParentOf(from) != ParentOf(to)) HAZMAP_RETURN_IF_ERROR(FsyncPath(ParentOf(from)));
  return Status::Ok();
}

Status WriteFileAtomicWith(const fs::path& path,
                           const std::function<Status(const fs::path& tmp)>& write) {
  const fs::path tmp = TempSibling(path);
  Status s = write(tmp);
  if (s.ok()) s = FsyncPath(tmp);
  if (s.ok()) s = RenameDurable(tmp, path);
  if (!s.ok()) {
    std::error_code ec;
    fs::remove(tmp, ec);
  }
  return s;
}

Status WriteFileAtomic(const fs::path& path, std::string_view bytes) {
  return WriteFileAtomicWith(path, [&](const fs::path& tmp) -> Status {
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) return Errno("create", tmp);
    size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
      if (n < 0) {
        if (errno == EINTR) continue;
        ::close(fd);
        return Errno("write", tmp);
      }
      done += static_cast<size_t>(n);
    }
    if (::close(fd) != 0) return Errno("close", tmp);
    return Status::Ok();
  });
}

Status RemoveAll(const fs::path& path) {
  std::error_code ec;
  fs::remove_all(path, ec);
  if (ec) return Internal("remove " + path.string() + ": " + ec.message());
  return Status::Ok();
}

Status DataDir::Create() const {
  for (const fs::path& p : {root_, root_ / "uploads", root_ / "sessions", root_ / "trash"}) {
    std::error_code ec;
    fs::create_directories(p, ec);
    if (ec) return Internal("create directory " + p.string() + ": " + ec.message());
  }
  return Status::Ok();
}

}  // namespace hazmap::storage
