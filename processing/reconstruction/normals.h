// Surface normals per point, for the fusion weights (views square to the
// surface count more): the smallest principal axis of each point's
// neighbourhood, turned to face the trajectory.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::reconstruction {

struct NormalOptions {
  int k = 16;                     // neighbours in the fit (PCA of them and the point)
  double search_radius_m = 0.25;  // neighbours farther than this are not used
  // A normal faces the nearest sensor position within this reach, m; beyond it
  // the nearest of an even subsample of the trajectory.
  double viewpoint_cell_m = 4.0;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct NormalStats {
  uint64_t points = 0;
  uint64_t fitted = 0;   // from >= 3 neighbours; the rest face their viewpoint
  uint64_t flipped = 0;  // turned to face the sensor
};

// Fills cloud.normal (unit, the cloud's frame). `viewpoints` are the sensor
// positions that saw the cloud (its trajectory), in the same frame; at least one.
Result<NormalStats> EstimateNormals(PointCloud& cloud,
                                    const std::vector<Eigen::Vector3d>& viewpoints,
                                    const NormalOptions& options = {},
                                    const Interrupter& interrupter = {});

}  // namespace hazmap::reconstruction
