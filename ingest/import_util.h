// Helpers shared by the importers (not a public header).
#pragma once

#include <filesystem>

#include "processing/core/status.h"

namespace hazmap::ingest::detail {

// Creates out_dir/lidar; refuses an existing out_dir.
inline Status PrepareOut(const std::filesystem::path& out_dir) {
  std::error_code ec;
  if (std::filesystem::exists(out_dir, ec))
    return FailedPrecondition(out_dir.string() + " already exists; choose a new --out directory");
  std::filesystem::create_directories(out_dir / "lidar", ec);
  if (ec) return Internal("create " + out_dir.string() + ": " + ec.message());
  return Status::Ok();
}

}  // namespace hazmap::ingest::detail
