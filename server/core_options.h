// hazmapd's core options: limits, caches and the defaults of new jobs. A
// header of its own so that the configuration need not include the core.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>

#include "pipeline/process_options.h"
#include "processing/ihm/linking.h"

namespace hazmap::server {

struct CoreOptions {
  std::filesystem::path data_dir;
  uint64_t max_upload_bytes = uint64_t{256} << 30;  // one session, all files
  uint64_t max_manifest_files = 1'000'000;
  uint64_t max_result_points = 50'000'000;    // PointsInRegion limit
  uint64_t max_gas_samples = 1'000'000;       // SampleGas points per call
  uint64_t max_label_voxels = 1'000'000;      // LabelsInRegion voxels listed per call
  uint64_t max_evidence_voxels = 200'000;     // Evidence: target voxels considered
  uint64_t max_trajectory_samples = 100'000;  // CheckTrajectory poses per call
  size_t deck_cache_size = 8;                 // deck plans kept in memory
  size_t map_cache_size = 4;                  // open session maps kept in memory
  ihm::LinkRuleOptions link_rules;            // how near an item's place an observation must be
  uint64_t min_unlisted_points = 200;         // smaller instances are not reported as unlisted
  uint64_t min_scanned_points = 200;          // a place with fewer map points was not scanned
  size_t queue_capacity = 64;                 // jobs waiting
  int workers = 1;                            // processing threads
  pipeline::ProcessOptions process;           // defaults for new jobs
};

}  // namespace hazmap::server
