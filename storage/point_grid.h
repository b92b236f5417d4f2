// Map points with their attributes in an OpenVDB points::PointDataGrid file.
// OpenVDB headers stay inside point_grid.cpp.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "processing/core/region.h"
#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::storage {

struct PointGridOptions {
  // Voxel of the PointDataGrid, m: the unit of spatial pruning in queries.
  // 0.5 m keeps leaves (8^3 voxels, 4 m) well filled for indoor scans.
  double grid_voxel_size_m = 0.5;
  // The de-duplication voxel the points came from, m; stored as metadata.
  double source_voxel_size_m = 0.0;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

// Writes `cloud_world` (world frame) as grid "points" with attribute "P" and,
// when present, "intensity". The file appears atomically at `path`.
Status WritePointGrid(const std::filesystem::path& path, const PointCloud& cloud_world,
                      const PointGridOptions& options);

// A loaded, read-only point grid; safe to query from many threads at once.
class PointGrid {
 public:
  static Result<std::shared_ptr<const PointGrid>> Open(const std::filesystem::path& path);
  ~PointGrid();

  uint64_t point_count() const;
  // Attribute names besides position, e.g. {"intensity"}.
  std::vector<std::string> attributes() const;
  double source_voxel_size_m() const;

  // Number of points inside `region`.
  uint64_t CountInRegion(const Region& region) const;
  // Calls `visit` with chunks of at most `chunk_points` points inside `region`,
  // in a deterministic order, until it returns false or `limit` points were sent.
  void VisitRegion(const Region& region, size_t chunk_points, uint64_t limit,
                   const std::function<bool(const PointCloud& chunk)>& visit) const;
  // Every point with its attributes, in one cloud (benchmarks, evaluation).
  PointCloud ReadAll() const;

 private:
  struct Impl;
  explicit PointGrid(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hazmap::storage
