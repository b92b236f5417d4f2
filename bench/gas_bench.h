// hazmap-bench gas: source localisation on simulated sessions, ours (Kernel
// DM+V with walls, lag compensation and a plume fit) against the ship-mapping paper's
// weight map on the same sessions, with and without lag compensation; and
// the time gas mapping takes.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <vector>

#include "bench/common.h"
#include "processing/core/status.h"

namespace hazmap::bench {

struct GasBenchOptions {
  std::vector<std::filesystem::path> sessions;  // `hazmap simulate` directories
  std::vector<std::filesystem::path> maps;      // their `hazmap process` maps (walls, trajectory)
  bool score = true;  // against truth/ (off: timing only, e.g. the ship preset)
};

Result<nlohmann::json> RunGasBench(const GasBenchOptions& options, const Progress& say);

}  // namespace hazmap::bench
