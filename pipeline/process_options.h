// The processing job's options: every stage's settings, and the JSON form
// recorded with each job and in map.json. No RPC.
#pragma once

#include <string>

#include "pipeline/evidence.h"
#include "pipeline/gas_mapping.h"
#include "pipeline/image_fusion.h"
#include "processing/core/status.h"
#include "processing/fusion/label_map.h"
#include "processing/reconstruction/accumulate.h"
#include "processing/reconstruction/denoise.h"
#include "processing/reconstruction/deskew.h"
#include "processing/reconstruction/normals.h"
#include "processing/reconstruction/refine.h"
#include "processing/reconstruction/statistical_outliers.h"
#include "storage/point_grid.h"

namespace hazmap::pipeline {

// The stages in order; each can be switched off (JSON keys in brackets).
struct ProcessOptions {
  bool deskew = true;  // per-point motion compensation with the trajectory ["deskew"]
  reconstruction::DeskewOptions deskew_options;
  bool refine = true;  // GICP of each frame against the map so far ["refine", "refine_*"]
  reconstruction::RefineOptions refine_options;
  reconstruction::AccumulateOptions accumulate;  // ["voxel_size_m", "min_range_m", "max_range_m"]
  bool denoise = true;  // density-gradient denoising ["denoise", "denoise_*"]
  reconstruction::DenoiseOptions denoise_options;
  bool remove_outliers = true;  // statistical outlier removal ["outliers", "outlier_*"]
  reconstruction::OutlierOptions outliers;
  bool normals = true;  // a unit normal per point, facing the trajectory ["normals", "normal_k"]
  reconstruction::NormalOptions normal_options;
  // Image colours and mask labels fused onto the points, when the session has
  // a camera ["fusion", "fusion_distance_share"]: the weighted-mean colour is stored.
  bool fusion = true;
  ImageFusionOptions fusion_options;
  // With fusion: the 5 cm label and colour grids, instances and their evidence
  // images (labels.vdb, labels.json) ["label_voxel_m", "evidence"].
  fusion::LabelMapOptions labels;
  bool evidence = true;
  EvidenceOptions evidence_options;
  // Gas maps and hotspots from gas.csv, when the session has one ["gas", "gas_*"].
  bool gas = true;
  GasOptions gas_options;
  // Also write the accumulated cloud before denoising, points_raw.vdb ["keep_raw"].
  bool keep_raw = true;
  storage::PointGridOptions grid;  // ["grid_voxel_size_m"]

  // Every option of the stages that run, and those the map's files need.
  Status Validate() const;
};

// The options as the JSON recorded with each job, and back. Unknown keys are
// an error naming the key; keys not given keep their value in `base`.
std::string ProcessOptionsToJson(const ProcessOptions& options);
Result<ProcessOptions> ProcessOptionsFromJson(const std::string& json,
                                              const ProcessOptions& base = {});

}  // namespace hazmap::pipeline
