// hazmap-bench planning: Bowyer–Watson Delaunay against CGAL's
// Delaunay_triangulation_2 on the same snapped points in the same run
// (correctness by exact predicates, time as a ratio), on random points and on
// deck slices of maps.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "bench/common.h"
#include "processing/status.h"

namespace hazmap::bench {

struct PlanningBenchOptions {
  size_t random_points = 1'000'000;  // uniform in a 1 km square
  int repeats = 3;                   // timing runs each; the median is reported
  uint32_t seed = 1;
  std::vector<std::string> maps;  // map directories whose deck slices are triangulated too
};

Result<nlohmann::json> RunPlanningBench(const PlanningBenchOptions& options, const Progress& say);

}  // namespace hazmap::bench
