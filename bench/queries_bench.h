// hazmap-bench queries: a load client for a running hazmapd. LabelsInRegion
// of random boxes on a session's labelled surfaces, one client for latency,
// then N concurrent clients for throughput, beside a no-op RPC (the health
// check) on the same server in the same run. Stops by itself.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "bench/common.h"
#include "processing/core/status.h"

namespace hazmap::bench {

struct QueriesBenchOptions {
  std::string server;  // HOST:PORT
  std::string token;
  std::string session_id;
  double box_m = 5.0;             // edge of the query boxes
  int latency_calls = 2000;       // sequential calls of one client
  int clients = 8;                // concurrent clients (one channel each)
  double seconds_per_phase = 10;  // each throughput phase
  uint32_t seed = 1;
  // The served session's map directory on this machine (DATA_DIR/sessions/ID/map):
  // also time, in process, the index against a plain scan of the points.
  std::string map_dir;
  int scan_calls = 200;
};

Result<nlohmann::json> RunQueriesBench(const QueriesBenchOptions& options, const Progress& say);

}  // namespace hazmap::bench
