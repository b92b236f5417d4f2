#include "eval/metrics.h"

#include "processing/core/voxel_key.h"

#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

namespace hazmap::eval {
SurfaceError SurfaceErrorOf(const sim::Scene& scene, const std::vector<Eigen::Vector3f>& points,
                            double cap_m, uint64_t max_points) {
  SurfaceError out;
  if (points.empty()) return out;
  const uint64_t stride = std::max<uint64_t>(1, (points.size() + max_points - 1) / max_points);
  const size_t n = (points.size() + stride - 1) / stride;
  std::vector<double> d(n);
  tbb::parallel_for(size_t(0), n, [&](size_t i) {
    const auto hit = scene.NearestSurface(points[i * stride].cast<double>(), cap_m);
    d[i] = hit ? hit->distance_m : cap_m;
  });
  double ss = 0, sum = 0;
  for (double v : d) ss += v * v, sum += v;
  out.points = n;
  out.rms_m = std::sqrt(ss / n);
  out.mean_m = sum / n;
  const size_t k = std::min(n - 1, size_t(std::ceil(0.95 * n)) - 1);
  std::nth_element(d.begin(), d.begin() + k, d.end());
  out.p95_m = d[k];
  return out;
}

std::optional<uint32_t> ShownPrimitive(const sim::Scene& scene, const Eigen::Vector3d& p,
                                       const Eigen::Vector3f& normal, double tolerance_m) {
  const std::optional<sim::Scene::Nearest> near = scene.NearestSurface(p, tolerance_m);
  if (!near) return std::nullopt;
  uint32_t shown = near->primitive;
  const Eigen::Vector3d n = normal.cast<double>();
  if (n.squaredNorm() > 0.5) {
    double best = 1e9;
    for (double side : {1.0, -1.0})
      if (const std::optional<sim::Hit> hit =
              scene.Raycast(p + 0.2 * side * n, -side * n, 0.0, 0.4))
        if (std::abs(hit->range_m - 0.2) < best)
          best = std::abs(hit->range_m - 0.2), shown = hit->primitive;
  }
  return shown;
}

Eigen::Vector3f SrgbOfAlbedo(const Eigen::Vector3f& albedo) {
  Eigen::Vector3f out;
  for (int c = 0; c < 3; ++c)
    out[c] = 255.f * std::pow(std::clamp(albedo[c], 0.f, 1.f), 1.f / 2.2f);
  return out;
}

double MedianNearestNeighbour(const std::vector<Eigen::Vector3f>& points, size_t stride,
                              double max_m) {
  if (points.size() < 2) return 0.0;
  const double cell = 0.05;
  std::unordered_map<uint64_t, std::vector<uint32_t>> grid;
  auto c = [&](float v) { return int64_t(std::floor(v / cell)); };
  for (uint32_t i = 0; i < points.size(); ++i)
    grid[PackVoxelKey(c(points[i].x()), c(points[i].y()), c(points[i].z()))].push_back(i);
  const size_t n = (points.size() + stride - 1) / stride;
  std::vector<double> nn(n);
  const int rings = int(std::ceil(max_m / cell));
  tbb::parallel_for(size_t(0), n, [&](size_t s) {
    const size_t i = s * stride;
    const Eigen::Vector3f& p = points[i];
    double best = max_m * max_m;
    for (int r = 0; r <= rings; ++r) {
      for (int64_t dz = -r; dz <= r; ++dz)
        for (int64_t dy = -r; dy <= r; ++dy)
          for (int64_t dx = -r; dx <= r; ++dx) {
            if (std::max({std::abs(dx), std::abs(dy), std::abs(dz)}) != r) continue;
            auto it = grid.find(PackVoxelKey(c(p.x()) + dx, c(p.y()) + dy, c(p.z()) + dz));
            if (it == grid.end()) continue;
            for (uint32_t j : it->second)
              if (j != i) best = std::min(best, double((points[j] - p).squaredNorm()));
          }
      if (best <= (r * cell) * (r * cell)) break;  // nothing nearer can lie farther out
    }
    nn[s] = std::sqrt(best);
  });
  std::nth_element(nn.begin(), nn.begin() + n / 2, nn.end());
  return nn[n / 2];
}

double Completeness(const std::vector<Eigen::Vector3f>& truth_samples,
                    const std::vector<Eigen::Vector3f>& map_points, double radius_m) {
  if (truth_samples.empty()) return 0.0;
  std::unordered_map<uint64_t, std::vector<uint32_t>> grid;
  grid.reserve(map_points.size());
  auto cell = [&](float v) { return int64_t(std::floor(v / radius_m)); };
  for (uint32_t i = 0; i < map_points.size(); ++i) {
    const Eigen::Vector3f& p = map_points[i];
    grid[PackVoxelKey(cell(p.x()), cell(p.y()), cell(p.z()))].push_back(i);
  }
  const float r2 = float(radius_m * radius_m);
  std::vector<uint8_t> covered(truth_samples.size(), 0);
  tbb::parallel_for(size_t(0), truth_samples.size(), [&](size_t i) {
    const Eigen::Vector3f& q = truth_samples[i];
    const int64_t cx = cell(q.x()), cy = cell(q.y()), cz = cell(q.z());
    for (int64_t dx = -1; dx <= 1 && !covered[i]; ++dx)
      for (int64_t dy = -1; dy <= 1 && !covered[i]; ++dy)
        for (int64_t dz = -1; dz <= 1 && !covered[i]; ++dz) {
          auto it = grid.find(PackVoxelKey(cx + dx, cy + dy, cz + dz));
          if (it == grid.end()) continue;
          for (uint32_t j : it->second)
            if ((map_points[j] - q).squaredNorm() <= r2) {
              covered[i] = 1;
              break;
            }
        }
  });
  return double(std::count(covered.begin(), covered.end(), 1)) / double(truth_samples.size());
}

Result<TrajectoryError> AbsoluteTrajectoryError(const std::vector<StampedPose>& truth,
                                                const std::vector<StampedPose>& estimate,
                                                double max_dt_s) {
  std::vector<Eigen::Vector3d> a, b;
  size_t j = 0;
  for (const StampedPose& t : truth) {
    while (j + 1 < estimate.size() && std::abs(estimate[j + 1].stamp_s - t.stamp_s) <=
                                          std::abs(estimate[j].stamp_s - t.stamp_s))
      ++j;
    if (j < estimate.size() && std::abs(estimate[j].stamp_s - t.stamp_s) <= max_dt_s) {
      a.push_back(estimate[j].T_world_lidar.translation());
      b.push_back(t.T_world_lidar.translation());
    }
  }
  if (a.size() < 3)
    return InvalidArgument("trajectory error needs at least 3 poses matched by stamp, got " +
                           std::to_string(a.size()));
  Eigen::Matrix3Xd src(3, a.size()), dst(3, b.size());
  for (size_t i = 0; i < a.size(); ++i) src.col(i) = a[i], dst.col(i) = b[i];
  const Eigen::Matrix4d T = Eigen::umeyama(src, dst, false);
  TrajectoryError e;
  e.matched = a.size();
  double ss = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double r = (T.topLeftCorner<3, 3>() * a[i] + T.topRightCorner<3, 1>() - b[i]).norm();
    ss += r * r;
    e.max_m = std::max(e.max_m, r);
  }
  e.rmse_m = std::sqrt(ss / a.size());
  return e;
}

void LabelConfusion::Add(uint16_t truth, uint16_t predicted, uint64_t count) {
  if (truth == 0) return;
  if (truth == predicted) {
    tp_[truth] += count;
    return;
  }
  fn_[truth] += count;
  if (predicted != 0) fp_[predicted] += count;
}

std::map<uint16_t, double> LabelConfusion::PerClassIou() const {
  std::map<uint16_t, double> iou;
  auto get = [](const std::map<uint16_t, uint64_t>& m, uint16_t c) {
    auto it = m.find(c);
    return it == m.end() ? uint64_t(0) : it->second;
  };
  for (const auto* m : {&tp_, &fp_, &fn_})
    for (const auto& [c, n] : *m) {
      const double tp = get(tp_, c), denom = tp + get(fp_, c) + get(fn_, c);
      iou[c] = denom > 0 ? tp / denom : 0.0;
    }
  return iou;
}

std::optional<double> LabelConfusion::MeanIou() const {
  const std::map<uint16_t, double> iou = PerClassIou();
  double sum = 0;
  int n = 0;
  for (const auto& [c, v] : iou) {
    if (InTruth(c)) sum += v, ++n;
  }
  if (n == 0) return std::nullopt;
  return sum / n;
}

double MeanAbsColorError(const std::vector<Eigen::Vector3f>& truth_rgb,
                         const std::vector<Eigen::Vector3f>& map_rgb) {
  const size_t n = std::min(truth_rgb.size(), map_rgb.size());
  if (n == 0) return 0.0;
  double sum = 0;
  for (size_t i = 0; i < n; ++i) sum += (truth_rgb[i] - map_rgb[i]).cwiseAbs().sum() / 3.0;
  return sum / n;
}

DetectionScore ScoreDetections(const std::vector<Eigen::Vector3d>& sources,
                               const std::vector<Eigen::Vector3d>& detections,
                               double match_radius_m) {
  DetectionScore s;
  if (detections.empty() || sources.empty()) {
    s.median_error_m = std::numeric_limits<double>::infinity();
    return s;
  }
  std::vector<double> err;
  size_t found = 0;
  for (const Eigen::Vector3d& src : sources) {
    double best = std::numeric_limits<double>::infinity();
    for (const Eigen::Vector3d& d : detections) best = std::min(best, (d - src).norm());
    err.push_back(best);
    found += best <= match_radius_m;
  }
  size_t true_detections = 0;
  for (const Eigen::Vector3d& d : detections) {
    double best = std::numeric_limits<double>::infinity();
    for (const Eigen::Vector3d& src : sources) best = std::min(best, (d - src).norm());
    true_detections += best <= match_radius_m;
  }
  std::sort(err.begin(), err.end());
  const size_t m = err.size();
  s.median_error_m = m % 2 ? err[m / 2] : 0.5 * (err[m / 2 - 1] + err[m / 2]);
  s.precision = double(true_detections) / detections.size();
  s.recall = double(found) / sources.size();
  return s;
}

PrecisionRecall ScoreFlags(const std::vector<bool>& truth, const std::vector<bool>& predicted) {
  uint64_t tp = 0, fp = 0, fn = 0;
  for (size_t i = 0; i < std::min(truth.size(), predicted.size()); ++i) {
    tp += truth[i] && predicted[i];
    fp += !truth[i] && predicted[i];
    fn += truth[i] && !predicted[i];
  }
  PrecisionRecall pr;
  pr.precision = tp + fp ? double(tp) / double(tp + fp) : 0.0;
  pr.recall = tp + fn ? double(tp) / double(tp + fn) : 0.0;
  return pr;
}

}  // namespace hazmap::eval
