// Poses between the samples of a trajectory.
#pragma once

#include <Eigen/Geometry>
#include <vector>

#include "processing/core/types.h"

namespace hazmap {

// Poses between trajectory samples: translation linear, rotation slerp.
// Outside the samples the first or last segment is extended at its velocity.
class TrajectoryInterpolator {
 public:
  // `poses` sorted by strictly increasing stamp (as ingest guarantees), >= 1.
  explicit TrajectoryInterpolator(std::vector<StampedPose> poses);
  Eigen::Isometry3d At(double stamp_s) const;
  const std::vector<StampedPose>& poses() const { return poses_; }

 private:
  std::vector<StampedPose> poses_;
};

}  // namespace hazmap
