// Binary little-endian PLY output of points (x y z float, optional intensity,
// normals nx ny nz, colour red green blue and a label with its confidence),
// written atomically. Opens in CloudCompare, MeshLab, Open3D.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "processing/core/status.h"

namespace hazmap::client {

struct PlyPoints {
  std::vector<float> xyz;        // x0 y0 z0 x1 ...
  std::vector<float> intensity;  // empty or one per point
  std::vector<float> normal;     // empty or nx0 ny0 nz0 nx1 ...
  std::vector<uint32_t> rgb;     // empty or 0xRRGGBB per point
  std::vector<uint32_t> label;   // empty or a class id per point (with label_confidence)
  std::vector<float> label_confidence;
  size_t size() const { return xyz.size() / 3; }
};

Status WritePly(const std::filesystem::path& path, const PlyPoints& points);

}  // namespace hazmap::client
