// Statistical outlier removal (as PCL's and Open3D's): a point goes when its
// mean distance to its k nearest neighbours is beyond the cloud's mean by
// std_ratio standard deviations. Multi-threaded with TBB and deterministic.
#pragma once

#include <cstdint>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::reconstruction {

struct OutlierOptions {
  int k = 16;                     // neighbours per point
  double std_ratio = 2.0;         // a point is an outlier when its mean neighbour distance exceeds
                                  // the cloud's mean by this many standard deviations
  double search_radius_m = 0.25;  // neighbours are looked for within this; fewer than k
                                  // found count the missing ones at this distance
  // The cloud's mean and standard deviation of the mean distances come from
  // every this-many-th point (1: all of them, as PCL). A sample spares the
  // search of most points (with k others within the threshold, a point is
  // kept on a count) and moves the threshold by a fraction of a percent.
  int statistics_step = 8;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct OutlierStats {
  uint64_t points = 0, removed = 0;
  double threshold_m = 0;  // mean neighbour distance beyond which points were removed
  uint64_t sampled = 0;    // points whose mean distances gave the threshold
};

// Statistical outlier removal (as PCL's StatisticalOutlierRemoval): removes
// points whose mean distance to their k nearest neighbours is unusual.
Result<OutlierStats> RemoveStatisticalOutliers(PointCloud& cloud, const OutlierOptions& options,
                                               const Interrupter& interrupter = {});

}  // namespace hazmap::reconstruction
