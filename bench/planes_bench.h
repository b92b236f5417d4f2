// hazmap-bench planes: how far points lie from planes fitted to planar
// patches, before and after denoising, on maps of real recordings (no truth
// needed: a flat wall's points should lie on a plane).
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <vector>

#include "bench/common.h"
#include "processing/core/status.h"

namespace hazmap::bench {

struct PlanesBenchOptions {
  std::vector<std::filesystem::path> map_dirs;  // each with points_raw.vdb and points.vdb
  double patch_m = 0.5;         // patches are cells of this size (the denoiser's outer voxels)
  int min_points = 100;         // raw points a patch needs
  double max_thickness = 0.25;  // planar: sqrt(l0) / sqrt(l1) of the raw points below this
  double min_extent_m = 0.1;    // and sqrt(l1) above this
};

Result<nlohmann::json> RunPlanesBench(const PlanesBenchOptions& options, const Progress& say);

}  // namespace hazmap::bench
