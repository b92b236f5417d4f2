// hazmap-bench visibility: ours against Open3D's hidden point removal.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "bench/common.h"
#include "processing/core/status.h"
#include "processing/visibility/visibility.h"

namespace hazmap::bench {

struct VisibilityBenchOptions {
  // Accuracy: a simulated session (with truth/) and its processed map.
  std::filesystem::path session_dir, map_dir;
  int poses = 20;      // frames spread over the session
  int hpr_poses = 20;  // of those, how many also run hidden point removal
  double box_m =
      20;  // the cloud: map points in a cube this wide around the pose (the ship-mapping paper's)
  visibility::VisibleVolumeOptions volume;  // ours: margin, smoothing (fov comes from calibration)
  bool on_truth_surface = true;  // the truth's surface points at the true poses (the method)
  bool on_map = true;            // the processed map at its refined poses (end to end)
  // Speed: a large session and map (the ship preset); a cube around the frame
  // grows until it holds speed_points.
  std::filesystem::path speed_session_dir, speed_map_dir;
  int speed_frame = -1;  // -1 = the middle frame
  uint64_t speed_points = 20'000'000;
  bool speed_hpr = true;
  // Latency: VisiblePoints through gRPC against a running hazmapd holding the
  // session (e.g. the small preset uploaded with `hazmap upload --wait`).
  std::string latency_server;  // HOST:PORT; empty = skip
  std::string latency_token;
  std::string latency_session_id;
  int latency_calls = 20;      // frames spread over the session, one call each
  int latency_server_pid = 0;  // > 0: also report the server's resident memory
};

Result<nlohmann::json> RunVisibilityBench(const VisibilityBenchOptions& options,
                                          const Progress& say);

}  // namespace hazmap::bench
