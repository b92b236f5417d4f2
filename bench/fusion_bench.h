// hazmap-bench fusion: labels and colours fused onto a simulated session's
// map, scored against the truth: fused-label mIoU against the input masks'
// mIoU on the same surfaces, and the colour error of the mean, the
// component median and the weighted mean.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <vector>

#include "bench/common.h"
#include "pipeline/image_fusion.h"
#include "processing/core/status.h"

namespace hazmap::bench {

struct FusionBenchOptions {
  std::vector<std::filesystem::path> sessions;  // `hazmap simulate` directories with camera
  std::vector<std::filesystem::path> maps;      // their maps (with normals)
  pipeline::ImageFusionOptions fusion;
  double surface_tolerance_m = 0.05;  // points further off every true surface are not scored
};

Result<nlohmann::json> RunFusionBench(const FusionBenchOptions& options, const Progress& say);

}  // namespace hazmap::bench
