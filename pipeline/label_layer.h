// A session's fused labels as files in its map directory: labels.vdb (the
// LabelMap's voxels, storage/label_grid.h) and labels.json (classes,
// instances and their evidence images). Written by the pipeline's "labels"
// stage, read by hazmapd and the offline tools. No RPC.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "ingest/camera.h"
#include "processing/core/status.h"
#include "processing/fusion/label_map.h"
#include "storage/catalog.h"

namespace hazmap::pipeline {

inline constexpr const char* kLabelGrids = "labels.vdb";
inline constexpr const char* kLabelManifest = "labels.json";

// labels.json's contents.
struct LabelManifest {
  double voxel_m = 0.05;
  std::vector<ingest::SurfaceClass> classes;  // the session's classes.json
  std::vector<storage::InstanceRecord> instances;
  std::vector<std::vector<fusion::ImageEvidence>> evidence;  // per instance, best first
};

// A class's name from `classes`, or "class N".
std::string ClassName(const std::vector<ingest::SurfaceClass>& classes, uint16_t label);

Status WriteLabelLayer(const std::filesystem::path& map_dir, const fusion::LabelMap& map,
                       const LabelManifest& manifest);
// nullopt when the map has no label layer.
Result<std::optional<LabelManifest>> ReadLabelManifest(const std::filesystem::path& map_dir);
// The grids; FAILED_PRECONDITION when the map has no label layer.
Result<fusion::LabelMap> ReadLabelGridsOf(const std::filesystem::path& map_dir);

// Per class over the whole map: voxels, points, instances, extent.
struct ClassTotals {
  uint16_t label = 0;
  uint64_t voxels = 0, points = 0;
  uint32_t instances = 0;
  double mean_confidence = 0;
  AxisAlignedBox bounds_m;
};
std::vector<ClassTotals> SummariseClasses(const fusion::LabelMap& map);

}  // namespace hazmap::pipeline
