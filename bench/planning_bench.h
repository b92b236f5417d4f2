// hazmap-bench planning: Bowyer–Watson Delaunay against CGAL's
// Delaunay_triangulation_2 on the same snapped points in the same run
// (correctness by exact predicates, time as a ratio), on random points and on
// deck slices of maps; doors and manholes found on simulated decks against
// the truth.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "bench/common.h"
#include "processing/core/status.h"
#include "processing/planning/collision.h"

namespace hazmap::bench {

struct PlanningBenchOptions {
  size_t random_points = 1'000'000;  // uniform in a 1 km square
  int repeats = 3;                   // timing runs each; the median is reported
  uint32_t seed = 1;
  // Simulated sessions and their processed maps, in the same order: each deck
  // sliced, triangulated against CGAL, and its openings scored against the truth.
  std::vector<std::string> sessions, maps;
  // Real lidar frames (PCD, sensor frame): the band |z| <= 0.5 m of each,
  // as 2D points at 1 cm, triangulated against CGAL too.
  std::vector<std::string> real_pcds;
  std::string png_dir;      // when set, a picture of every deck's plan
  int paths_per_deck = 50;  // between random free points, checked against the scene
  double path_clearance_m = 0.3;
  // Collision warnings: straight passes of a sphere by structure, half of
  // them designed closer than the safe distance.
  int trajectories_per_deck = 70;
  double trajectory_radius_m = 0.25;
  double trajectory_speed_mps = 0.5;
  double safe_distance_m = 0.4;
  double horizon_s = 3.0;
  planning::StructureDistanceOptions field;  // the map's distance field, as the server builds it
  // CheckTrajectory latency through gRPC: a running hazmapd and a session
  // with a map; random 100-sample trajectories inside the map's bounds.
  std::string server, token, session_id;
  int rpc_calls = 1000;
};

Result<nlohmann::json> RunPlanningBench(const PlanningBenchOptions& options, const Progress& say);

}  // namespace hazmap::bench
