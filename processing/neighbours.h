// Neighbours in a point cloud by hash grids: points bucketed by cell, and the
// exact k nearest of every point within a radius. Shared by the denoiser, the
// outlier removal and the normals.
#pragma once

#include <cstdint>
#include <functional>
#include <span>
#include <unordered_map>
#include <vector>

#include "processing/status.h"
#include "processing/types.h"

namespace hazmap {

// Points bucketed by a cubic cell; keys sorted, so iteration is deterministic.
struct PointBuckets {
  PointBuckets(const PointCloud& cloud, double cell_m);
  uint64_t Key(const Eigen::Vector3f& p) const;
  const std::vector<uint32_t>* Find(int64_t x, int64_t y, int64_t z) const;

  std::unordered_map<uint64_t, std::vector<uint32_t>> cells;
  std::vector<uint64_t> keys;
  double cell_m;
};

// Finite points whose cells at `cell_m` fit the voxel key; else the error.
Status CheckVoxelKeyRange(const PointCloud& cloud, double cell_m, const char* what);

struct KNearestOptions {
  int k = 16;                     // neighbours per point, [1, 256]
  double search_radius_m = 0.25;  // none farther than this; fewer than k may be found
};

struct Neighbour {
  float d2_m2;  // squared distance
  uint32_t index;
};

// Calls visit(i, neighbours) once for every point i, from TBB worker threads:
// the k nearest other points within the radius (fewer where there are
// fewer), in no particular order. Exact, whatever the density. CANCELLED when
// `interrupter` says so.
Status VisitKNearest(const PointCloud& cloud, const KNearestOptions& options,
                     const Interrupter& interrupter,
                     const std::function<void(uint32_t i, std::span<const Neighbour>)>& visit);

}  // namespace hazmap
