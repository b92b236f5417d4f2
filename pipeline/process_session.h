// One session's processing job: ingest's frames -> processing's stages ->
// storage's map grids. Used by hazmapd's job queue and the offline CLI. No RPC.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/process_options.h"
#include "processing/core/status.h"
#include "storage/catalog.h"
#include "storage/point_grid.h"

namespace hazmap::pipeline {

// Progress over the whole job: stage name, fraction of the job in [0, 1].
struct JobProgress {
  std::function<bool()> is_cancelled;
  std::function<void(std::string_view stage, double fraction, std::string_view message)> report;
};

// A map directory holds the grids and a manifest (map.json: stages, options,
// counts). In a data dir it is DATA_DIR/sessions/<id>/map/.
inline constexpr const char* kPointsGrid = "points.vdb";
inline constexpr const char* kRawPointsGrid = "points_raw.vdb";
inline constexpr const char* kMapManifest = "map.json";
inline constexpr const char* kRefinedTrajectory = "trajectory_refined.txt";
// The points grid as the catalog records it, relative to the session directory.
inline constexpr const char* kPointsGridFile = "map/points.vdb";

// The map directory's points grid. NOT_FOUND, saying how to write one, when
// the directory holds no map.
Result<std::shared_ptr<const storage::PointGrid>> OpenMapPoints(
    const std::filesystem::path& map_dir);

// Reads every frame under `raw_dir`, deskews and accumulates the posed frames,
// denoises and removes outliers, and writes `map_dir/points.vdb` (the final
// points), `points_raw.vdb` (before denoising), the gas layer (gas.vdb,
// gas.json) when raw_dir has gas.csv, and `map.json` (map_dir is created). Thread counts come from
// the caller's TBB arena. Returns the map's catalog record (session id left empty for the caller).
Result<storage::MapRecord> ProcessSession(const std::filesystem::path& raw_dir,
                                          const std::vector<storage::FrameRecord>& frames,
                                          const std::filesystem::path& map_dir,
                                          const ProcessOptions& options,
                                          const JobProgress& progress);

}  // namespace hazmap::pipeline
