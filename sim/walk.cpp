#include "sim/walk.h"

#include <algorithm>
#include <cmath>

#include "sim/rng.h"

namespace hazmap::sim {
namespace {

using Eigen::Vector3d;

// Position of the feet, rig height and speed along the path, interpolated.
struct PathPoint {
  Vector3d floor;
  double height, speed;
  PathPoint Lerp(const PathPoint& o, double f) const {
    return {floor + f * (o.floor - floor), height + f * (o.height - height),
            speed + f * (o.speed - speed)};
  }
};

std::vector<PathPoint> Chaikin(std::vector<PathPoint> p, int iterations) {
  for (int it = 0; it < iterations && p.size() > 2; ++it) {
    std::vector<PathPoint> q;
    q.reserve(2 * p.size());
    q.push_back(p.front());
    for (size_t i = 0; i + 1 < p.size(); ++i) {
      q.push_back(p[i].Lerp(p[i + 1], 0.25));
      q.push_back(p[i].Lerp(p[i + 1], 0.75));
    }
    q.push_back(p.back());
    p = std::move(q);
  }
  return p;
}

double WrapPi(double a) { return std::remainder(a, 2.0 * M_PI); }

}  // namespace

Walk Walk::Plan(const std::vector<Waypoint>& tour, const WalkOptions& o, uint64_t seed) {
  Rng rng = Rng::For(seed, 2);
  // There and back again until the walk is long enough.
  std::vector<PathPoint> pts;
  auto push = [&](const Waypoint& w) {
    if (!pts.empty() && (pts.back().floor - w.floor_m).norm() < 1e-6) return;
    pts.push_back({w.floor_m, w.rig_height_m, w.speed_mps});
  };
  double length = 0;
  for (int pass = 0; pts.empty() || length < o.max_speed_mps * o.duration_s + 2.0; ++pass) {
    if (pass % 2 == 0)
      for (const Waypoint& w : tour) push(w);
    else
      for (auto it = tour.rbegin(); it != tour.rend(); ++it) push(*it);
    length = 0;
    for (size_t i = 1; i < pts.size(); ++i) length += (pts[i].floor - pts[i - 1].floor).norm();
    if (tour.size() < 2) break;
  }
  pts = Chaikin(pts, 4);

  // Arc length at each path point.
  std::vector<double> s(pts.size(), 0.0);
  for (size_t i = 1; i < pts.size(); ++i)
    s[i] = s[i - 1] + (pts[i].floor - pts[i - 1].floor).norm();
  auto at = [&](double arc) {
    arc = std::clamp(arc, 0.0, s.back());
    const size_t i =
        std::min<size_t>(std::upper_bound(s.begin(), s.end(), arc) - s.begin(), s.size() - 1);
    if (i == 0) return pts[0];
    const double span = s[i] - s[i - 1];
    return pts[i - 1].Lerp(pts[i], span > 0 ? (arc - s[i - 1]) / span : 0.0);
  };

  Walk walk;
  walk.start_s_ = o.start_stamp_s;
  const size_t n = size_t(std::ceil(o.duration_s / kSamplePeriod_s)) + 1;
  walk.samples_.reserve(n);
  const double phase_v = rng.Uniform(0, 2 * M_PI), phase_look = rng.Uniform(0, 2 * M_PI),
               phase_pitch = rng.Uniform(0, 2 * M_PI), phase_roll = rng.Uniform(0, 2 * M_PI);
  double arc = 0, yaw = 0;
  for (size_t k = 0; k < n; ++k) {
    const double t = k * kSamplePeriod_s;
    const PathPoint p = at(arc);
    const Vector3d ahead = at(arc + 0.4).floor - at(arc - 0.4).floor;
    const double heading = ahead.head<2>().norm() > 1e-3 ? std::atan2(ahead.y(), ahead.x()) : yaw;
    if (k == 0) yaw = heading;
    const double turn =
        std::clamp(4.0 * WrapPi(heading - yaw) * kSamplePeriod_s,
                   -o.max_yaw_rate_rad_s * kSamplePeriod_s, o.max_yaw_rate_rad_s * kSamplePeriod_s);
    yaw += turn;
    const double step = 2.0 * M_PI * o.step_hz * t;
    Sample smp;
    const Vector3d side(-std::sin(yaw), std::cos(yaw), 0.0);
    smp.position_m = p.floor + Vector3d(0, 0, p.height + o.bob_amplitude_m * std::sin(step)) +
                     side * 0.012 * std::sin(0.5 * step);
    smp.yaw = yaw + o.look_around_rad * std::sin(2 * M_PI * 0.11 * t + phase_look);
    smp.pitch = 0.06 * std::sin(2 * M_PI * 0.17 * t + phase_pitch);
    smp.roll = 0.03 * std::sin(0.5 * step + phase_roll);
    walk.samples_.push_back(smp);
    const double v = std::clamp(p.speed * (1.0 + 0.08 * std::sin(2 * M_PI * arc / 6.1 + phase_v)),
                                o.min_speed_mps, o.max_speed_mps);
    if (k + 1 < n) arc += v * kSamplePeriod_s;
  }
  walk.length_m_ = std::min(arc, s.back());
  return walk;
}

Eigen::Isometry3d Walk::PoseAt(double stamp_s) const {
  const double x =
      std::clamp((stamp_s - start_s_) / kSamplePeriod_s, 0.0, double(samples_.size() - 1));
  const size_t i = std::min<size_t>(size_t(x), samples_.size() - 2);
  const double f = x - double(i);
  const Sample& a = samples_[i];
  const Sample& b = samples_[i + 1];
  auto lerp = [f](double u, double v) { return u + f * (v - u); };
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = a.position_m + f * (b.position_m - a.position_m);
  T.linear() = (Eigen::AngleAxisd(lerp(a.yaw, b.yaw), Vector3d::UnitZ()) *
                Eigen::AngleAxisd(lerp(a.pitch, b.pitch), Vector3d::UnitY()) *
                Eigen::AngleAxisd(lerp(a.roll, b.roll), Vector3d::UnitX()))
                   .toRotationMatrix();
  return T;
}

}  // namespace hazmap::sim
