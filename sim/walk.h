// The rig's true motion: a hand-carried walk along a ship tour, sampled at
// 200 Hz (the IMU rate) and interpolated in between.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "sim/ship.h"

namespace hazmap::sim {

struct WalkOptions {
  double start_stamp_s = 1765000000.0;  // first sample's stamp (2025-12-06)
  double duration_s = 10.0;             // the tour is walked there and back until this is covered
  double min_speed_mps = 0.3, max_speed_mps = 0.6;
  double bob_amplitude_m = 0.015, step_hz = 1.8;  // vertical head bob at the step rate
  double look_around_rad = 0.25;                  // slow yaw sway around the heading
  double max_yaw_rate_rad_s = 0.9;
};

class Walk {
 public:
  static constexpr double kSamplePeriod_s = 0.005;

  static Walk Plan(const std::vector<Waypoint>& tour, const WalkOptions& options, uint64_t seed);

  // World <- rig (the lidar frame) at a stamp within [start_s, end_s].
  Eigen::Isometry3d PoseAt(double stamp_s) const;
  double start_s() const { return start_s_; }
  double end_s() const { return start_s_ + kSamplePeriod_s * double(samples_.size() - 1); }
  // Path length walked, m.
  double length_m() const { return length_m_; }

 private:
  struct Sample {
    Eigen::Vector3d position_m;
    double yaw, pitch, roll;  // rad, applied as Rz(yaw) Ry(pitch) Rx(roll)
  };
  std::vector<Sample> samples_;
  double start_s_ = 0;
  double length_m_ = 0;
};

}  // namespace hazmap::sim
