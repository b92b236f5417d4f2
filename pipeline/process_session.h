// One session's processing job: ingest's frames -> processing's stages ->
// storage's map grids. Used by hazmapd's job queue and the offline CLI. No RPC.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "processing/accumulate.h"
#include "processing/status.h"
#include "storage/catalog.h"
#include "storage/point_grid.h"

namespace hazmap::pipeline {

struct ProcessOptions {
  AccumulateOptions accumulate;
  storage::PointGridOptions grid;
};

// The options as the JSON recorded with each job, and back. Unknown keys are
// an error naming the key.
std::string ProcessOptionsToJson(const ProcessOptions& options);
Result<ProcessOptions> ProcessOptionsFromJson(const std::string& json);

// Progress over the whole job: stage name, fraction of the job in [0, 1].
struct JobProgress {
  std::function<bool()> is_cancelled;
  std::function<void(std::string_view stage, double fraction, std::string_view message)> report;
};

// A map directory holds the grids and a manifest (map.json: stages, options,
// counts). In a data dir it is DATA_DIR/sessions/<id>/map/.
inline constexpr const char* kPointsGrid = "points.vdb";
inline constexpr const char* kMapManifest = "map.json";
// The points grid as the catalog records it, relative to the session directory.
inline constexpr const char* kPointsGridFile = "map/points.vdb";

// Reads every frame under `raw_dir`, accumulates the posed frames, and writes
// `map_dir/points.vdb` and `map_dir/map.json` (map_dir is created). Returns the
// map's catalog record (session id left empty for the caller).
Result<storage::MapRecord> ProcessSession(const std::filesystem::path& raw_dir,
                                          const std::vector<storage::FrameRecord>& frames,
                                          const std::filesystem::path& map_dir,
                                          const ProcessOptions& options,
                                          const JobProgress& progress);

}  // namespace hazmap::pipeline
