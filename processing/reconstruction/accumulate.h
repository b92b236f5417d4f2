// Accumulation of posed lidar frames into one world cloud with voxel
// de-duplication: every occupied voxel keeps the centroid (and mean intensity)
// of the points that fell into it.
#pragma once

#include <cstdint>
#include <memory>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::reconstruction {

struct AccumulateOptions {
  // Edge of the de-duplication voxel, m. Must be > 0. Keys cover +-2^20 voxels
  // per axis (+-21 km at 2 cm).
  double voxel_size_m = 0.02;
  // Points nearer than this to the sensor (rig, operator) are dropped, m.
  double min_range_m = 0.1;
  // Points farther than this are dropped, m (MID-360 spec range is 40 m).
  double max_range_m = 100.0;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

class VoxelAccumulator {
 public:
  explicit VoxelAccumulator(const AccumulateOptions& options);
  ~VoxelAccumulator();
  VoxelAccumulator(VoxelAccumulator&&) noexcept;
  VoxelAccumulator& operator=(VoxelAccumulator&&) noexcept;

  // Transforms `frame_lidar` by T_world_lidar and merges it. Non-finite points
  // are skipped. Fails if a point leaves the key range.
  Status Add(const PointCloud& frame_lidar, const Eigen::Isometry3d& T_world_lidar);

  size_t voxel_count() const;
  // Points added so far, including the ones merged into a voxel.
  uint64_t points_added() const;
  // One point per voxel, ordered by voxel key (deterministic), with the count of
  // returns it merges. Intensity is present if every added frame had it.
  PointCloud Extract() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hazmap::reconstruction
