// Motion compensation of lidar frames: SE(3) interpolation of the trajectory
// and deskewing of each point from the pose at its own time to the frame's.
#pragma once

#include <Eigen/Geometry>
#include <optional>
#include <span>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/trajectory.h"
#include "processing/core/types.h"

namespace hazmap::reconstruction {

struct DeskewOptions {
  // Interpolation step: points within the same step share one pose, s. 1 ms
  // keeps the error below 0.5 mm at walking speed.
  double pose_step_s = 0.001;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

// An IMU sample in the lidar's axes: angular rate, and specific force (what
// an accelerometer reads: acceleration less gravity).
struct ImuMotionSample {
  double stamp_s = 0;
  Eigen::Vector3d rate_lidar_rad_s = Eigen::Vector3d::Zero();
  Eigen::Vector3d specific_force_lidar_mps2 = Eigen::Vector3d::Zero();
};

// The sensor's motion over [stamp_s, stamp_s + duration_s] relative to its
// pose at stamp_s, for DeskewFrame, from the IMU: rotation integrated from
// the gyro, translation from the accelerometer. A walking rig's velocity
// changes within a step; pose jitter over one frame would bend it. The
// velocity is the one that carries the sensor from pose `a` to pose `b`
// (earlier, a.stamp_s < b.stamp_s <= stamp_s; z up in the world frame) under
// the measured accelerations. nullopt when `imu` (sorted by stamp) does not
// cover [a.stamp_s, stamp_s + duration_s].
std::optional<TrajectoryInterpolator> ImuFrameMotion(std::span<const ImuMotionSample> imu,
                                                     const StampedPose& a, const StampedPose& b,
                                                     double stamp_s, double duration_s);

// Re-expresses every point of `frame` (sensor frame at stamp + t_s[i]) in the
// sensor frame at `stamp_s`. A frame without per-point times is left as it is.
void DeskewFrame(PointCloud& frame, double stamp_s, const TrajectoryInterpolator& trajectory,
                 const DeskewOptions& options = {});

}  // namespace hazmap::reconstruction
