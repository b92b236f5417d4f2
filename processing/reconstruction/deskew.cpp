#include "processing/reconstruction/deskew.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

namespace hazmap::reconstruction {

Status DeskewOptions::Validate() const {
  if (!(pose_step_s > 0)) return InvalidArgument("deskew: pose_step_s must be > 0");
  return Status::Ok();
}

std::optional<TrajectoryInterpolator> ImuFrameMotion(std::span<const ImuMotionSample> imu,
                                                     const StampedPose& a, const StampedPose& b,
                                                     double stamp_s, double duration_s) {
  const double end_s = stamp_s + duration_s;
  if (!(a.stamp_s < b.stamp_s && b.stamp_s <= stamp_s) || imu.size() < 2) return {};
  auto before = [](const ImuMotionSample& m, double t) { return m.stamp_s < t; };
  auto first = std::lower_bound(imu.begin(), imu.end(), a.stamp_s, before);
  if (first == imu.end() || (first->stamp_s > a.stamp_s && first == imu.begin())) return {};
  if (first->stamp_s > a.stamp_s) --first;
  if (imu.back().stamp_s < end_s) return {};
  // Dead reckoning from a at zero velocity; each interval between samples
  // turns and accelerates at the mean of its two samples. Velocity is added
  // afterwards: it only adds v (t - a.stamp_s) to every position.
  const Eigen::Vector3d gravity(0, 0, -9.80665);
  struct State {
    double t;
    Eigen::Quaterniond q;  // world <- lidar
    Eigen::Vector3d p, v;  // world, from a, without a's velocity
  };
  std::vector<State> states;
  State x{a.stamp_s, Eigen::Quaterniond(a.T_world_lidar.linear()), Eigen::Vector3d::Zero(),
          Eigen::Vector3d::Zero()};
  auto add_until = [&](double t_next, const ImuMotionSample& s0, const ImuMotionSample& s1) {
    const double dt = t_next - x.t;
    if (dt <= 0) return;
    const Eigen::Vector3d w = 0.5 * (s0.rate_lidar_rad_s + s1.rate_lidar_rad_s);
    const Eigen::Quaterniond q_mid =
        x.q * Eigen::Quaterniond(Eigen::AngleAxisd(0.5 * w.norm() * dt, w.normalized()));
    const Eigen::Vector3d acc =
        q_mid * (0.5 * (s0.specific_force_lidar_mps2 + s1.specific_force_lidar_mps2)) + gravity;
    x.p += x.v * dt + 0.5 * acc * dt * dt;
    x.v += acc * dt;
    if (w.norm() > 0)
      x.q = x.q * Eigen::Quaterniond(Eigen::AngleAxisd(w.norm() * dt, w.normalized()));
    x.q.normalize();
    x.t = t_next;
  };
  states.push_back(x);
  // Stops at b, at the frame's stamp, and at every sample up to the frame's end.
  for (auto it = first; std::next(it) != imu.end() && x.t < end_s; ++it) {
    const double seg_end = std::min(end_s, std::next(it)->stamp_s);
    for (double stop : {b.stamp_s, stamp_s})
      if (stop > x.t && stop < seg_end) {
        add_until(stop, *it, *std::next(it));
        states.push_back(x);
      }
    add_until(seg_end, *it, *std::next(it));
    states.push_back(x);
  }
  auto at = [&](double t) -> const State& {
    return *std::min_element(states.begin(), states.end(), [t](const State& l, const State& r) {
      return std::abs(l.t - t) < std::abs(r.t - t);
    });
  };
  const State& sb = at(b.stamp_s);
  const double T = b.stamp_s - a.stamp_s;
  const Eigen::Vector3d v_a =
      (b.T_world_lidar.translation() - a.T_world_lidar.translation() - sb.p) / T;
  const State& s0 = at(stamp_s);
  const Eigen::Quaterniond q0_inv = s0.q.conjugate();
  const Eigen::Vector3d p0 = s0.p + v_a * (s0.t - a.stamp_s);
  std::vector<StampedPose> poses;
  for (const State& s : states) {
    if (s.t < s0.t) continue;
    Eigen::Isometry3d T_rel = Eigen::Isometry3d::Identity();
    T_rel.linear() = (q0_inv * s.q).toRotationMatrix();
    T_rel.translation() = q0_inv * (s.p + v_a * (s.t - a.stamp_s) - p0);
    if (!poses.empty() && s.t <= poses.back().stamp_s) continue;
    poses.push_back({s.t, T_rel});
  }
  if (poses.size() < 2) return {};
  return TrajectoryInterpolator(std::move(poses));
}

void DeskewFrame(PointCloud& frame, double stamp_s, const TrajectoryInterpolator& trajectory,
                 const DeskewOptions& options) {
  if (!frame.has_time() || frame.size() == 0) return;
  const Eigen::Isometry3d frame_inv = trajectory.At(stamp_s).inverse();
  std::unordered_map<int64_t, Eigen::Isometry3f> cache;
  for (size_t i = 0; i < frame.size(); ++i) {
    const int64_t step = int64_t(std::floor(frame.t_s[i] / options.pose_step_s));
    auto [entry, fresh] = cache.try_emplace(step);
    if (fresh)
      entry->second =
          (frame_inv * trajectory.At(stamp_s + (step + 0.5) * options.pose_step_s)).cast<float>();
    frame.xyz_m[i] = entry->second * frame.xyz_m[i];
  }
}

}  // namespace hazmap::reconstruction
