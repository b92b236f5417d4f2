#include "sim/sensors.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "sim/rng.h"

namespace hazmap::sim {
namespace {

using Eigen::Vector3d;

constexpr double kDeg = M_PI / 180.0;
constexpr double kGravity_mps2 = 9.80665;
constexpr double kPoseStep_s = 0.001;  // the sensor pose is taken every millisecond of a frame

double Frac(double x) { return x - std::floor(x); }

}  // namespace

bool InLidarFov(const LidarModel& model, const Vector3d& dir_sensor) {
  const double el = std::atan2(dir_sensor.z(), dir_sensor.head<2>().norm());
  return el >= model.elevation_min_deg * kDeg && el <= model.elevation_max_deg * kDeg;
}

LidarFrame ScanFrame(const Scene& scene, const Walk& walk, const LidarModel& m, uint64_t index,
                     double stamp_s, uint64_t seed) {
  Rng rng = Rng::For(seed, 3, index);
  const int n = m.points_per_frame;
  const int pose_count = int(std::ceil(m.frame_period_s / kPoseStep_s)) + 1;
  std::vector<Eigen::Isometry3d> poses(pose_count);
  for (int j = 0; j < pose_count; ++j) poses[j] = walk.PoseAt(stamp_s + j * kPoseStep_s);

  LidarFrame f;
  f.cloud.xyz_m.reserve(n);
  f.cloud.intensity.reserve(n);
  f.cloud.t_s.reserve(n);
  f.surface_world_m.reserve(n);
  const double az_offset = Frac(double(index) * 0.6180339887498949);
  const double el_lo = m.elevation_min_deg * kDeg,
               el_span = (m.elevation_max_deg - m.elevation_min_deg) * kDeg;
  for (int i = 0; i < n; ++i) {
    const double t = m.frame_period_s * i / n;
    const Eigen::Isometry3d& T = poses[std::min(pose_count - 1, int(t / kPoseStep_s))];
    // Non-repetitive pattern: azimuth sweeps the frame, elevation follows a
    // low-discrepancy sequence over the whole recording.
    const double az = 2.0 * M_PI * (i + az_offset) / n;
    const double el =
        el_lo +
        el_span * Frac(double(index * uint64_t(n) + uint64_t(i)) * 0.7548776662466927 + 0.5);
    const Vector3d dir_s(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    const Vector3d o = T.translation(), d = T.linear() * dir_s;
    const std::optional<Hit> hit = scene.Raycast(o, d, 0.0, m.max_range_m);
    // Draw the same random numbers for every ray so that one ray's fate does not
    // shift another's.
    const double u_outlier = rng.Uniform(), u_kind = rng.Uniform(), u_range = rng.Uniform();
    const double u_angle = rng.Uniform(), u_mix = rng.Uniform(), noise = rng.Normal(),
                 i_noise = rng.Normal();
    if (!hit || hit->range_m < m.min_range_m) continue;
    const double r = hit->range_m;
    double measured;
    bool outlier = false, mixed = false;
    if (u_outlier < m.outlier_share) {
      outlier = true;
      measured =
          u_kind < 0.7 ? m.min_range_m + u_range * (r - m.min_range_m) : r + 0.3 + 2.7 * u_range;
    } else {
      // The beam footprint: a second ray at the divergence angle.
      Vector3d u =
          d.cross(std::abs(d.z()) < 0.9 ? Vector3d::UnitZ() : Vector3d::UnitX()).normalized();
      const Vector3d v = d.cross(u);
      const double phi = 2.0 * M_PI * u_angle;
      const Vector3d d2 =
          (d + m.beam_divergence_rad * (std::cos(phi) * u + std::sin(phi) * v)).normalized();
      const std::optional<Hit> hit2 = scene.Raycast(o, d2, 0.0, m.max_range_m);
      const double r2 = hit2 ? hit2->range_m : m.max_range_m;
      if (std::abs(r2 - r) > m.depth_edge_m && u_mix < m.mixed_pixel_share) {
        mixed = true;
        measured = r + (0.2 + 0.6 * u_range) * (r2 - r);
      } else {
        measured = r + m.range_noise_m * noise;
      }
    }
    if (measured < m.min_range_m || measured > m.max_range_m) continue;
    const uint32_t k = uint32_t(f.cloud.xyz_m.size());
    f.cloud.xyz_m.push_back((dir_s * measured).cast<float>());
    f.cloud.t_s.push_back(float(t));
    const ClassInfo& cls = Classes()[scene.primitives[hit->primitive].class_id - 1];
    const double incidence = std::abs(hit->normal.dot(d));
    double intensity = outlier ? 5.0 + 20.0 * u_range
                               : 255.0 * cls.reflectivity * (0.25 + 0.75 * incidence) /
                                         (1.0 + (r / 25.0) * (r / 25.0)) +
                                     2.0 * i_noise;
    f.cloud.intensity.push_back(float(std::clamp(intensity, 0.0, 255.0)));
    if (outlier) {
      f.outlier.push_back(k);
    } else {
      if (mixed) f.mixed.push_back(k);
      f.surface_world_m.push_back((o + d * r).cast<float>());
    }
  }
  return f;
}

bool IsVisible(const Scene& scene, const LidarModel& model, const Eigen::Isometry3d& T_world_lidar,
               const Vector3d& p_world, double surface_tolerance_m) {
  const Vector3d o = T_world_lidar.translation();
  const Vector3d ray = p_world - o;
  const double range = ray.norm();
  if (range < model.min_range_m || range > model.max_range_m) return false;
  const Vector3d dir = ray / range;
  if (!InLidarFov(model, T_world_lidar.linear().transpose() * dir)) return false;
  return !scene.Raycast(o, dir, 0.0, range - surface_tolerance_m).has_value();
}

Eigen::Isometry3d CameraModel::DefaultMount() {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  Eigen::Matrix3d r;
  r.col(0) = -Vector3d::UnitY();  // camera x (right) = lidar -y
  r.col(1) = -Vector3d::UnitZ();  // camera y (down) = lidar -z
  r.col(2) = Vector3d::UnitX();   // camera z (forward) = lidar x
  T.linear() = r;
  T.translation() = Vector3d(0.05, 0.0, -0.08);
  return T;
}

CameraImage RenderImage(const Scene& scene, const CameraModel& cam,
                        const Eigen::Isometry3d& T_world_camera, const SegmenterFaults& faults,
                        uint64_t index, uint64_t seed) {
  const int w = cam.width, h = cam.height;
  const size_t n = size_t(w) * h;
  CameraImage img;
  img.rgb.assign(n * 3, 0);
  img.class_id.assign(n, 0);
  img.instance.assign(n, 0);
  Rng rng = Rng::For(seed, 4, index);
  const double exposure = rng.Uniform(0.8, 1.25);
  const Vector3d o = T_world_camera.translation();
  const int room = scene.CompartmentAt(o);
  const double ambient = 0.25 + 0.3 * Rng::For(seed, 5, uint64_t(room + 1)).Uniform();
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      // Undistort the pixel (radtan, fixed-point iteration) to get its ray.
      const double xd = (u - cam.cx) / cam.fx, yd = (v - cam.cy) / cam.fy;
      double x = xd, y = yd;
      for (int it = 0; it < 8; ++it) {
        const double r2 = x * x + y * y, radial = 1 + cam.k1 * r2 + cam.k2 * r2 * r2;
        const double dx = 2 * cam.p1 * x * y + cam.p2 * (r2 + 2 * x * x);
        const double dy = cam.p1 * (r2 + 2 * y * y) + 2 * cam.p2 * x * y;
        x = (xd - dx) / radial;
        y = (yd - dy) / radial;
      }
      const Vector3d d = (T_world_camera.linear() * Vector3d(x, y, 1.0)).normalized();
      const size_t px = size_t(v) * w + u;
      const double noise = rng.Normal();
      const std::optional<Hit> hit = scene.Raycast(o, d, 0.02, 60.0);
      if (!hit) continue;
      const Primitive& prim = scene.primitives[hit->primitive];
      img.class_id[px] = prim.class_id;
      img.instance[px] = prim.instance_id;
      const Vector3d p = o + d * hit->range_m;
      const Eigen::Vector3f albedo = scene.ColorAt(hit->primitive, p);
      const double lamp = std::abs(hit->normal.dot(d)) / (1.0 + std::pow(hit->range_m / 5.0, 2));
      const double light = (ambient + 0.8 * lamp) * exposure;
      for (int c = 0; c < 3; ++c) {
        const double value = std::clamp(albedo[c] * light + 0.01 * noise, 0.0, 1.0);
        img.rgb[px * 3 + c] = uint8_t(std::lround(255.0 * std::pow(value, 1.0 / 2.2)));
      }
    }
  }

  // The segmenter: one mask per instance, some shifted, missed or wrong.
  std::map<uint32_t, std::pair<uint16_t, uint64_t>> instances;  // id -> class, pixels
  for (size_t px = 0; px < n; ++px)
    if (img.instance[px]) {
      auto& e = instances[img.instance[px]];
      e.first = img.class_id[px];
      ++e.second;
    }
  struct MaskFault {
    bool drawn;
    uint16_t cls;
    uint8_t conf;
    int dx, dy;
  };
  std::map<uint32_t, MaskFault> fault;
  for (const auto& [id, e] : instances) {
    Rng r = Rng::For(seed ^ 0x5EC3E47ull, id, index);
    MaskFault mf;
    mf.drawn = e.second >= uint64_t(faults.min_instance_px) && !r.Chance(faults.missed_share);
    const bool wrong = r.Chance(faults.wrong_share);
    mf.cls = wrong ? uint16_t(1 + (e.first - 1 + 1 + r.Index(kClassCount - 2)) % (kClassCount - 1))
                   : e.first;
    mf.conf = uint8_t(std::lround(255.0 * (wrong ? r.Uniform(0.15, 0.45) : r.Uniform(0.55, 0.95))));
    const int b = faults.boundary_shift_px;
    mf.dx = int(r.Index(2 * b + 1)) - b;
    mf.dy = int(r.Index(2 * b + 1)) - b;
    fault[id] = mf;
  }
  img.mask.assign(n, 0);
  img.confidence.assign(n, 0);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const uint32_t id = img.instance[size_t(v) * w + u];
      if (!id) continue;
      const MaskFault& mf = fault[id];
      const int tu = u + mf.dx, tv = v + mf.dy;
      if (!mf.drawn || tu < 0 || tv < 0 || tu >= w || tv >= h) continue;
      const size_t t = size_t(tv) * w + tu;
      if (mf.conf > img.confidence[t]) {  // overlapping masks: the more confident wins
        img.mask[t] = mf.cls;
        img.confidence[t] = mf.conf;
      }
    }
  return img;
}

std::vector<ImuSample> SimulateImu(const Walk& walk, const ImuModel& m, uint64_t seed) {
  Rng rng = Rng::For(seed, 7);
  const Vector3d gyro_bias(rng.Normal(0, m.gyro_bias_rad_s), rng.Normal(0, m.gyro_bias_rad_s),
                           rng.Normal(0, m.gyro_bias_rad_s));
  const Vector3d accel_bias(rng.Normal(0, m.accel_bias_mps2), rng.Normal(0, m.accel_bias_mps2),
                            rng.Normal(0, m.accel_bias_mps2));
  const double dt = 1.0 / m.rate_hz;
  auto imu_pose = [&](double t) {
    Eigen::Isometry3d T = walk.PoseAt(t);
    T.translation() += T.linear() * m.t_lidar_imu_m;
    return T;
  };
  std::vector<ImuSample> out;
  for (double t = walk.start_s() + dt; t + dt <= walk.end_s() + 1e-9; t += dt) {
    const Eigen::Isometry3d a = imu_pose(t - dt), b = imu_pose(t), c = imu_pose(t + dt);
    const Eigen::AngleAxisd rot(a.linear().transpose() * c.linear());
    const Vector3d omega_a = rot.axis() * rot.angle() / (2 * dt);  // in frame a, ~ frame b
    const Vector3d accel_w = (c.translation() - 2 * b.translation() + a.translation()) / (dt * dt);
    ImuSample s;
    s.stamp_s = t;
    s.gyro_rad_s = b.linear().transpose() * a.linear() * omega_a + gyro_bias +
                   m.gyro_noise_rad_s * Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
    s.accel_mps2 = b.linear().transpose() * (accel_w + Vector3d(0, 0, kGravity_mps2)) + accel_bias +
                   m.accel_noise_mps2 * Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
    out.push_back(s);
  }
  return out;
}

LaggedSensor::LaggedSensor(double t90_s, double initial)
    : tau_s_(t90_s / std::log(10.0)), y_(initial) {}

double LaggedSensor::Step(double c, double dt_s) {
  y_ = c + (y_ - c) * std::exp(-dt_s / tau_s_);
  return y_;
}

}  // namespace hazmap::sim
