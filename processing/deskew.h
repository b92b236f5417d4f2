// Motion compensation of lidar frames: SE(3) interpolation of the trajectory
// and deskewing of each point from the pose at its own time to the frame's.
#pragma once

#include <Eigen/Geometry>
#include <vector>

#include "processing/status.h"
#include "processing/types.h"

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

struct DeskewOptions {
  // Interpolation step: points within the same step share one pose, s. 1 ms
  // keeps the error below 0.5 mm at walking speed.
  double pose_step_s = 0.001;
};

// Re-expresses every point of `frame` (sensor frame at stamp + t_s[i]) in the
// sensor frame at `stamp_s`. A frame without per-point times is left as it is.
void DeskewFrame(PointCloud& frame, double stamp_s, const TrajectoryInterpolator& trajectory,
                 const DeskewOptions& options = {});

}  // namespace hazmap
