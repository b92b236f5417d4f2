#include "processing/core/trajectory.h"

#include <algorithm>

namespace hazmap {
namespace {

Eigen::Isometry3d Interpolate(const StampedPose& a, const StampedPose& b, double t) {
  const double f = (t - a.stamp_s) / (b.stamp_s - a.stamp_s);
  const Eigen::Quaterniond qa(a.T_world_lidar.linear()), qb(b.T_world_lidar.linear());
  Eigen::Quaterniond q;
  if (f >= 0 && f <= 1) {
    q = qa.slerp(f, qb);
  } else {  // extrapolate the segment's rotation rate
    const Eigen::AngleAxisd delta(qa.conjugate() * qb);
    q = qa * Eigen::Quaterniond(Eigen::AngleAxisd(delta.angle() * f, delta.axis()));
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = a.T_world_lidar.translation() +
                    f * (b.T_world_lidar.translation() - a.T_world_lidar.translation());
  return T;
}

}  // namespace

TrajectoryInterpolator::TrajectoryInterpolator(std::vector<StampedPose> poses)
    : poses_(std::move(poses)) {}

Eigen::Isometry3d TrajectoryInterpolator::At(double t) const {
  if (poses_.size() == 1) return poses_[0].T_world_lidar;
  auto it = std::upper_bound(poses_.begin(), poses_.end(), t,
                             [](double v, const StampedPose& p) { return v < p.stamp_s; });
  size_t i = size_t(it - poses_.begin());
  i = std::clamp<size_t>(i, 1, poses_.size() - 1);
  return Interpolate(poses_[i - 1], poses_[i], t);
}

}  // namespace hazmap
