// hazmap-bench reconstruction: our GICP refinement against PCL's
// GeneralizedIterativeClosestPoint on the same frames and guesses, and our
// denoise + outlier removal against PCL's and Open3D's statistical outlier
// removal on the same cloud, with the simulator's truth for both.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>

#include "bench/common.h"
#include "processing/core/status.h"

namespace hazmap::bench {

struct ReconstructionBenchOptions {
  std::filesystem::path session_dir;  // simulated (its truth/ gives poses and outlier flags)
  bool gicp = true, sor = true;       // which parts to run
  int first_frame = -1;               // -1 = the session's middle
  // GICP: frames registered by both from the true pose moved by a fixed
  // perturbation; the target is the `map_frames` frames before, at true poses
  // (ours: its map window set to as many).
  int gicp_frames = 50;
  int map_frames = 20;
  double perturb_m = 0.10, perturb_deg = 2.0;
  // SOR: this many frames at their true poses, accumulated as the pipeline
  // does (voxel_m centroids; 0 = every return a point of its own).
  int cloud_frames = 200;
  double voxel_m = 0.02;
  // Rounds in which each of the three runs once; each one's fastest is kept.
  int sor_repeats = 1;
};

Result<nlohmann::json> RunReconstructionBench(const ReconstructionBenchOptions& options,
                                              const Progress& say);

}  // namespace hazmap::bench
