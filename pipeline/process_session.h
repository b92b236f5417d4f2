// One session's processing job: ingest's frames -> processing's stages ->
// storage's map grids. Used by hazmapd's job queue and the offline CLI. No RPC.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/evidence.h"
#include "pipeline/gas_mapping.h"
#include "pipeline/image_fusion.h"
#include "processing/accumulate.h"
#include "processing/denoise.h"
#include "processing/deskew.h"
#include "processing/label_map.h"
#include "processing/normals.h"
#include "processing/refine.h"
#include "processing/status.h"
#include "storage/catalog.h"
#include "storage/point_grid.h"

namespace hazmap::pipeline {

// The stages in order; each can be switched off (JSON keys in brackets).
struct ProcessOptions {
  bool deskew = true;  // per-point motion compensation with the trajectory ["deskew"]
  DeskewOptions deskew_options;
  bool refine = true;  // GICP of each frame against the map so far ["refine", "refine_*"]
  RefineOptions refine_options;
  AccumulateOptions accumulate;  // ["voxel_size_m", "min_range_m", "max_range_m"]
  bool denoise = true;           // density-gradient denoising ["denoise", "denoise_*"]
  DenoiseOptions denoise_options;
  bool remove_outliers = true;  // statistical outlier removal ["outliers", "outlier_*"]
  OutlierOptions outliers;
  bool normals = true;  // a unit normal per point, facing the trajectory ["normals", "normal_k"]
  NormalOptions normal_options;
  // Image colours and mask labels fused onto the points, when the session has
  // a camera ["fusion", "fusion_distance_share"]: the weighted-mean colour is stored.
  bool fusion = true;
  ImageFusionOptions fusion_options;
  // With fusion: the 5 cm label and colour grids, instances and their evidence
  // images (labels.vdb, labels.json) ["label_voxel_m", "evidence"].
  LabelMapOptions labels;
  bool evidence = true;
  EvidenceOptions evidence_options;
  // Gas maps and hotspots from gas.csv, when the session has one ["gas", "gas_*"].
  bool gas = true;
  GasOptions gas_options;
  // Also write the accumulated cloud before denoising, points_raw.vdb ["keep_raw"].
  bool keep_raw = true;
  storage::PointGridOptions grid;  // ["grid_voxel_size_m"]
};

// The options as the JSON recorded with each job, and back. Unknown keys are
// an error naming the key; keys not given keep their value in `base`.
std::string ProcessOptionsToJson(const ProcessOptions& options);
Result<ProcessOptions> ProcessOptionsFromJson(const std::string& json,
                                              const ProcessOptions& base = {});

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
