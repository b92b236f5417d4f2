#include "processing/refine.h"

#include "processing/voxel_key.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <deque>
#include <unordered_map>
#include <vector>

namespace hazmap {
namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;

Matrix3d Skew(const Vector3d& v) {
  Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

struct VoxelSum {
  uint32_t count = 0;
  Vector3d sum = Vector3d::Zero();
  Matrix3d outer = Matrix3d::Zero();
};

// The mean of the frame's finite points in each cell, after T.
std::vector<Vector3d> CellMeans(const PointCloud& frame, const Eigen::Isometry3d& T,
                                double cell_m) {
  struct Cell {
    uint32_t count = 0;
    Vector3d sum = Vector3d::Zero();
  };
  std::unordered_map<uint64_t, Cell> cells;
  for (const Eigen::Vector3f& pf : frame.xyz_m) {
    if (!pf.allFinite()) continue;
    const Vector3d p = T * pf.cast<double>();
    Cell& c = cells[VoxelKeyOf(p, cell_m)];
    ++c.count, c.sum += p;
  }
  std::vector<Vector3d> means;
  means.reserve(cells.size());
  for (const auto& [k, c] : cells) means.push_back(c.sum / c.count);
  return means;
}

struct Distribution {
  Vector3d mean;
  Matrix3d info;  // inverse covariance
};

}  // namespace

struct LocalMapRefiner::Impl {
  RefineOptions o;
  std::unordered_map<uint64_t, VoxelSum> voxels;
  // Each frame's part of `voxels`, oldest first, when the map is a window.
  std::deque<std::vector<std::pair<uint64_t, VoxelSum>>> history;
  // Mean and covariance per voxel with enough points, refreshed after inserts.
  // Inverse covariances (information) are cached; inserts mark their voxels.
  mutable std::unordered_map<uint64_t, Distribution> cache;
  mutable std::vector<uint64_t> touched;

  void Refresh() const {
    std::sort(touched.begin(), touched.end());
    touched.erase(std::unique(touched.begin(), touched.end()), touched.end());
    const Matrix3d floor = Matrix3d::Identity() * o.covariance_floor_m * o.covariance_floor_m;
    for (uint64_t k : touched) {
      auto it = voxels.find(k);
      if (it == voxels.end() || it->second.count < uint32_t(o.min_points_per_voxel)) {
        cache.erase(k);
        continue;
      }
      const VoxelSum& v = it->second;
      const Vector3d mean = v.sum / v.count;
      const Matrix3d cov = v.outer / v.count - mean * mean.transpose() + floor;
      cache[k] = Distribution{mean, cov.inverse()};
    }
    touched.clear();
  }
};

LocalMapRefiner::LocalMapRefiner(const RefineOptions& options) : impl_(std::make_unique<Impl>()) {
  impl_->o = options;
}
LocalMapRefiner::~LocalMapRefiner() = default;
LocalMapRefiner::LocalMapRefiner(LocalMapRefiner&&) noexcept = default;
LocalMapRefiner& LocalMapRefiner::operator=(LocalMapRefiner&&) noexcept = default;

size_t LocalMapRefiner::voxel_count() const { return impl_->voxels.size(); }

void LocalMapRefiner::Insert(const PointCloud& frame, const Eigen::Isometry3d& T) {
  Impl& m = *impl_;
  std::unordered_map<uint64_t, VoxelSum> part;
  auto add_point = [&](const Vector3d& p) {
    VoxelSum& v = part[VoxelKeyOf(p, m.o.map_voxel_m)];
    ++v.count;
    v.sum += p;
    v.outer += p * p.transpose();
  };
  if (m.o.map_cell_m > 0) {
    for (const Vector3d& p : CellMeans(frame, T, m.o.map_cell_m)) add_point(p);
  } else {
    for (const Eigen::Vector3f& pf : frame.xyz_m)
      if (pf.allFinite()) add_point(T * pf.cast<double>());
  }
  for (const auto& [k, add] : part) {
    VoxelSum& v = m.voxels[k];
    v.count += add.count, v.sum += add.sum, v.outer += add.outer;
    m.touched.push_back(k);
  }
  if (m.o.map_window_frames <= 0) return;
  m.history.emplace_back(part.begin(), part.end());
  while (m.history.size() > size_t(m.o.map_window_frames)) {
    for (const auto& [k, old] : m.history.front()) {
      auto it = m.voxels.find(k);
      VoxelSum& v = it->second;
      v.count -= old.count, v.sum -= old.sum, v.outer -= old.outer;
      if (v.count == 0) m.voxels.erase(it);
      m.touched.push_back(k);
    }
    m.history.pop_front();
  }
}

RefineResult LocalMapRefiner::Refine(const PointCloud& frame,
                                     const Eigen::Isometry3d& guess) const {
  const RefineOptions& o = impl_->o;
  RefineResult result;
  result.T_world_lidar = guess;
  impl_->Refresh();
  if (impl_->cache.empty()) {
    result.accepted = true;
    return result;
  }
  const std::vector<Vector3d> pts =
      CellMeans(frame, Eigen::Isometry3d::Identity(), o.source_voxel_m);
  if (pts.empty()) return result;

  Eigen::Isometry3d T = guess;
  const double max_r2 = o.max_residual_m * o.max_residual_m;
  size_t inliers = 0;
  double sq = 0;
  for (int it = 0; it < o.max_iterations; ++it) {
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    inliers = 0;
    sq = 0;
    for (const Vector3d& p : pts) {
      const Vector3d q = T * p;
      const Distribution* match = nullptr;
      if (!o.search_neighbours) {
        auto found = impl_->cache.find(VoxelKeyOf(q, o.map_voxel_m));
        if (found != impl_->cache.end()) match = &found->second;
      } else {
        const int64_t cx = int64_t(std::floor(q.x() / o.map_voxel_m)),
                      cy = int64_t(std::floor(q.y() / o.map_voxel_m)),
                      cz = int64_t(std::floor(q.z() / o.map_voxel_m));
        static constexpr int kFace[7][3] = {{0, 0, 0},  {1, 0, 0}, {-1, 0, 0}, {0, 1, 0},
                                            {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
        double best = INFINITY;
        for (const auto& d : kFace) {
          auto found = impl_->cache.find(PackVoxelKey(cx + d[0], cy + d[1], cz + d[2]));
          if (found == impl_->cache.end()) continue;
          const double e = (q - found->second.mean).squaredNorm();
          if (e < best) {
            best = e;
            match = &found->second;
          }
        }
      }
      if (match == nullptr) continue;
      const Vector3d r = q - match->mean;
      if (r.squaredNorm() > max_r2) continue;
      const Matrix3d& W = match->info;
      Eigen::Matrix<double, 3, 6> J;
      J.leftCols<3>() = -Skew(q - T.translation());  // rotation about the sensor
      J.rightCols<3>() = Matrix3d::Identity();
      H += J.transpose() * W * J;
      b += J.transpose() * W * r;
      ++inliers;
      sq += r.squaredNorm();
    }
    if (inliers < 6) break;
    const Eigen::Matrix<double, 6, 1> delta = H.ldlt().solve(-b);
    if (!delta.allFinite()) break;
    const Vector3d w = delta.head<3>();
    Eigen::Isometry3d D = Eigen::Isometry3d::Identity();
    if (w.norm() > 0) D.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    D.translation() = delta.tail<3>();
    // q' = R (q - c) + c + t for the sensor position c.
    const Vector3d c = T.translation();
    T = Eigen::Translation3d(c) * D * Eigen::Translation3d(-c) * T;
    result.iterations = it + 1;
    if (delta.norm() < o.convergence_m) break;
  }
  result.inlier_share = double(inliers) / pts.size();
  result.rms_residual_m = inliers ? std::sqrt(sq / inliers) : 0.0;
  const Eigen::Isometry3d correction = T * guess.inverse();
  const double angle_deg = Eigen::AngleAxisd(correction.linear()).angle() * 180.0 / M_PI;
  result.accepted = result.inlier_share >= o.min_inlier_share &&
                    correction.translation().norm() <= o.max_correction_m &&
                    angle_deg <= o.max_correction_deg && T.matrix().allFinite();
  if (result.accepted) result.T_world_lidar = T;
  return result;
}

Result<MapAlignment> AlignMaps(const PointCloud& source, const PointCloud& target,
                               const Eigen::Isometry3d& guess, const MapAlignmentOptions& o) {
  if (source.size() == 0 || target.size() == 0)
    return FailedPrecondition("a map to align has no points");
  MapAlignment out;
  out.T_target_source = guess;
  RefineResult last;
  for (double residual : o.residuals_m) {
    RefineOptions r;
    // A point meets the target voxel it falls in: coarse voxels first, so the
    // first passes see across the initial offset.
    r.map_voxel_m = std::max(o.map_voxel_m, residual);
    r.source_voxel_m = o.source_voxel_m;
    r.min_points_per_voxel = 3;
    r.max_iterations = o.iterations_per_pass;
    r.max_residual_m = residual;
    r.min_inlier_share = 0;
    r.search_neighbours = true;
    r.map_cell_m = 0;  // an accumulated map is evenly spaced already
    r.max_correction_m = o.max_correction_m;
    r.max_correction_deg = o.max_correction_deg;
    LocalMapRefiner refiner(r);
    refiner.Insert(target, Eigen::Isometry3d::Identity());
    last = refiner.Refine(source, out.T_target_source);
    if (!last.accepted) break;
    out.T_target_source = last.T_world_lidar;
    out.iterations += last.iterations;
  }
  const Eigen::Isometry3d step = guess.inverse() * out.T_target_source;
  const double moved_m = step.translation().norm();
  const double turned_deg = Eigen::AngleAxisd(step.linear()).angle() * 180.0 / M_PI;
  if (!last.accepted || moved_m > o.max_correction_m || turned_deg > o.max_correction_deg)
    return FailedPrecondition("the maps did not align within " +
                              std::to_string(o.max_correction_m) + " m and " +
                              std::to_string(o.max_correction_deg) +
                              " degrees of the guess; give reference points for a better guess");
  out.inlier_share = last.inlier_share;
  out.rms_residual_m = last.rms_residual_m;
  if (out.inlier_share < o.min_inlier_share)
    return FailedPrecondition(
        "the maps overlap too little: " + std::to_string(int(100 * out.inlier_share)) +
        "% of the map matched the reference within " + std::to_string(o.residuals_m.back()) + " m");
  return out;
}

}  // namespace hazmap
