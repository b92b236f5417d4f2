// PCD frames: header validation with file/line errors, full reads through
// PCL (pcd.cpp is ingest's only PCL translation unit), and a binary writer.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::ingest {

struct PcdHeader {
  std::vector<std::string> fields;
  std::vector<int> sizes;
  std::vector<char> types;
  std::vector<int> counts;
  uint64_t width = 0;
  uint64_t height = 0;
  uint64_t points = 0;
  std::string data;  // ascii | binary | binary_compressed
  uint64_t header_bytes = 0;
};

// Parses and checks the header and, for binary data, that the body is complete.
// Cheap: reads only the header. Errors name the file (as `display_name`) and line.
Result<PcdHeader> ReadPcdHeader(const std::filesystem::path& path, const std::string& display_name);

// Reads x y z and, when present, intensity and t into a PointCloud.
Result<PointCloud> ReadPcd(const std::filesystem::path& path, const std::string& display_name);

// The packed colour field ("rgb" float-packed or "rgba" uint32, 0x00RRGGBB) of a
// PCD, one entry per point in file order, so an organized cloud keeps its grid.
struct PcdColors {
  uint64_t width = 0, height = 0;
  std::vector<uint8_t> rgb;  // 3 bytes per point
};
Result<PcdColors> ReadPcdColors(const std::filesystem::path& path, const std::string& display_name);

// Writes a binary PCD with fields x y z [intensity] [t] (all float32).
Status WritePcdBinary(const std::filesystem::path& path, const PointCloud& cloud);

}  // namespace hazmap::ingest
