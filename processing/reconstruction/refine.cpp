#include "processing/reconstruction/refine.h"

#include "processing/core/voxel_key.h"
#include "processing/core/voxel_map.h"

#include <tbb/parallel_for.h>
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <deque>
#include <unordered_map>
#include <vector>

namespace hazmap::reconstruction {
namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;

Matrix3d Skew(const Vector3d& v) {
  Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// Points (or cell means) and the returns they stand for.
struct VoxelSum {
  uint32_t count = 0, returns = 0;
  Vector3d sum = Vector3d::Zero();
  Matrix3d outer = Matrix3d::Zero();

  void Add(const Vector3d& p, uint32_t n = 1) {
    ++count, returns += n, sum += p, outer += p * p.transpose();
  }
  void Add(const VoxelSum& v) {
    count += v.count, returns += v.returns, sum += v.sum, outer += v.outer;
  }
  void Subtract(const VoxelSum& v) {
    count -= v.count, returns -= v.returns, sum -= v.sum, outer -= v.outer;
  }
};

struct CellMean {
  Vector3d p;
  uint32_t returns;
};

// The mean of the frame's finite points in each cell, after T.
std::vector<CellMean> CellMeans(const PointCloud& frame, const Eigen::Isometry3d& T,
                                double cell_m) {
  struct Cell {
    uint32_t count = 0;
    Vector3d sum = Vector3d::Zero();
  };
  VoxelMap<Cell> cells;
  for (const Eigen::Vector3f& pf : frame.xyz_m) {
    if (!pf.allFinite()) continue;
    const Vector3d p = T * pf.cast<double>();
    Cell& c = cells[VoxelKeyOf(p, cell_m)];
    ++c.count, c.sum += p;
  }
  std::vector<CellMean> means;  // in the order the cells were first met
  means.reserve(cells.size());
  for (const Cell& c : cells.values()) means.push_back({c.sum / c.count, c.count});
  return means;
}

// The way the surface that a frame's points in each voxel (after T) sample
// faces: the normal of their plane, turned toward the sensor, or where they
// are no plane (an edge, a pipe seen end on, fewer than 6 points; thicker
// than a quarter of their narrower spread, in variance) the way to the
// sensor. Raw points, not cell means: 3 to 6 cell means gave planes noisy
// enough to roll the `ship` track (BENCHMARKS).
std::unordered_map<uint64_t, Vector3d> FacingNormals(const PointCloud& frame,
                                                     const Eigen::Isometry3d& T, double voxel_m) {
  std::unordered_map<uint64_t, VoxelSum> sums;
  for (const Eigen::Vector3f& pf : frame.xyz_m)
    if (pf.allFinite()) {
      const Vector3d p = T * pf.cast<double>();
      sums[VoxelKeyOf(p, voxel_m)].Add(p);
    }
  std::unordered_map<uint64_t, Vector3d> normals;
  normals.reserve(sums.size());
  for (const auto& [k, v] : sums) {
    const Vector3d mean = v.sum / v.count;
    Vector3d to_sensor = T.translation() - mean;
    to_sensor = to_sensor.norm() > 1e-9 ? Vector3d(to_sensor.normalized()) : Vector3d::UnitZ();
    Vector3d& n = normals[k] = to_sensor;
    if (v.count < 6) continue;
    Eigen::SelfAdjointEigenSolver<Matrix3d> eig;
    eig.computeDirect(v.outer / v.count - mean * mean.transpose());
    const Vector3d l = eig.eigenvalues();  // ascending
    if (eig.info() != Eigen::Success || !(l(0) < 0.25 * l(1))) continue;
    const Vector3d plane = eig.eigenvectors().col(0);
    n = plane.dot(to_sensor) >= 0 ? plane : Vector3d(-plane);
  }
  return normals;
}

// The facing normal of voxel `key`; the way from p to the sensor where the
// voxel has none (a cell mean rounded across its border).
Vector3d FacingAt(const std::unordered_map<uint64_t, Vector3d>& facing, uint64_t key,
                  const Vector3d& p, const Vector3d& sensor) {
  const auto it = facing.find(key);
  if (it != facing.end()) return it->second;
  const Vector3d d = sensor - p;
  return d.norm() > 1e-9 ? Vector3d(d.normalized()) : Vector3d::UnitZ();
}

// Two normals less than 90 degrees apart face the same way: the faces of a
// voxel are its surfaces' sides, not the parts of an edge or a pipe. At 60
// degrees (and 3 faces) the `ship` walk's track was worse (BENCHMARKS).
constexpr double kSameFacing = 0;
constexpr int kMaxFaces = RefineOptions::kMaxMapFaces;
// A distribution needs this many points (cell means) besides its returns.
constexpr uint32_t kMinMeansPerDistribution = 3;

// The points of a voxel that face one way: their sums, and the sum of the
// facing normals of the frames that added them, each weighted by its count.
struct Face {
  VoxelSum points;
  Vector3d normal_sum = Vector3d::Zero();
};
struct Voxel {
  std::array<Face, kMaxFaces> faces;
};
// One frame's points in one voxel, and the face they joined.
struct FramePart {
  uint64_t key;
  int face;
  VoxelSum points;
  Vector3d normal_sum;
};

struct Distribution {
  Vector3d mean;
  Matrix3d info;  // inverse covariance
  Vector3d normal;
};
struct Distributions {
  int n = 0;
  std::array<Distribution, kMaxFaces> d;
};

}  // namespace

struct LocalMapRefiner::Impl {
  RefineOptions o;
  VoxelMap<Voxel> voxels;
  // Each frame's part of `voxels`, oldest first, when the map is a window.
  std::deque<std::vector<FramePart>> history;
  // Mean and covariance per face with enough points, refreshed after inserts.
  // Inverse covariances (information) are cached; inserts mark their voxels.
  mutable VoxelMap<Distributions> cache;
  mutable std::vector<uint64_t> touched;

  int faces() const { return std::clamp(o.map_faces, 1, kMaxFaces); }

  // The face of `v` that points facing `normal` join: the one facing most
  // nearly that way, else an empty one, else the nearest.
  int FaceFor(const Voxel& v, const Vector3d& normal) const {
    int best = -1, empty = -1;
    double best_dot = -2;
    for (int f = 0; f < faces(); ++f) {
      const Face& face = v.faces[f];
      if (face.points.count == 0) {
        if (empty < 0) empty = f;
        continue;
      }
      const double d = face.normal_sum.normalized().dot(normal);
      if (d > best_dot) best_dot = d, best = f;
    }
    if (best >= 0 && (best_dot >= kSameFacing || empty < 0)) return best;
    return empty;
  }

  void Refresh() const {
    std::sort(touched.begin(), touched.end());
    touched.erase(std::unique(touched.begin(), touched.end()), touched.end());
    const Matrix3d floor = Matrix3d::Identity() * o.covariance_floor_m * o.covariance_floor_m;
    for (uint64_t k : touched) {
      const Voxel* voxel = voxels.Find(k);
      Distributions ds;
      if (voxel != nullptr)
        for (const Face& f : voxel->faces) {
          if (f.points.returns < uint32_t(std::max(o.min_points_per_voxel, 1)) ||
              f.points.count < kMinMeansPerDistribution)
            continue;
          const VoxelSum& v = f.points;
          const Vector3d mean = v.sum / v.count;
          const Matrix3d cov = v.outer / v.count - mean * mean.transpose() + floor;
          ds.d[ds.n++] = Distribution{mean, cov.inverse(), f.normal_sum.normalized()};
        }
      if (ds.n == 0)
        cache.Erase(k);
      else
        cache[k] = ds;
    }
    touched.clear();
  }

  // The distribution of the voxel at `key` that a point facing `normal`
  // (world frame) matches, or null.
  const Distribution* Match(uint64_t key, const Vector3d& normal) const {
    const Distributions* found = cache.Find(key);
    if (found == nullptr) return nullptr;
    const Distributions& ds = *found;
    // One face: the map saw one side, and the point matches it whichever
    // way it faces (an edge, a tree, a pole seen from elsewhere).
    if (ds.n == 1) return &ds.d[0];
    const Distribution* best = nullptr;
    double best_dot = kSameFacing;
    for (int i = 0; i < ds.n; ++i) {
      const double d = ds.d[i].normal.dot(normal);
      if (d >= best_dot) best_dot = d, best = &ds.d[i];
    }
    return best;
  }
};

Status RefineOptions::Validate() const {
  if (!(map_voxel_m > 0) || !(source_voxel_m > 0))
    return InvalidArgument("refine_map_voxel_m and refine_source_voxel_m must be > 0");
  if (!(map_cell_m >= 0 && map_cell_m < map_voxel_m))
    return InvalidArgument(
        "refine_map_cell_m must be at least 0 (0: every point) and below refine_map_voxel_m");
  if (map_faces < 1 || map_faces > kMaxMapFaces)
    return InvalidArgument("refine_map_faces must be in 1 .. " + std::to_string(kMaxMapFaces));
  if (max_iterations < 1 || map_window_frames < 0 || min_points_per_voxel < 1)
    return InvalidArgument(
        "refine: refine_iterations >= 1, refine_map_window_frames >= 0, min_points_per_voxel >= 1");
  if (!(min_inlier_share >= 0 && min_inlier_share <= 1) || !(max_correction_m > 0) ||
      !(max_correction_deg > 0))
    return InvalidArgument(
        "refine: refine_min_inlier_share in 0 .. 1, refine_max_correction_m and _deg > 0");
  return Status::Ok();
}

LocalMapRefiner::LocalMapRefiner(const RefineOptions& options) : impl_(std::make_unique<Impl>()) {
  impl_->o = options;
}
LocalMapRefiner::~LocalMapRefiner() = default;
LocalMapRefiner::LocalMapRefiner(LocalMapRefiner&&) noexcept = default;
LocalMapRefiner& LocalMapRefiner::operator=(LocalMapRefiner&&) noexcept = default;

size_t LocalMapRefiner::voxel_count() const { return impl_->voxels.size(); }

void LocalMapRefiner::Insert(const PointCloud& frame, const Eigen::Isometry3d& T) {
  Impl& m = *impl_;
  std::unordered_map<uint64_t, VoxelSum> sums;
  if (m.o.map_cell_m > 0) {
    for (const CellMean& c : CellMeans(frame, T, m.o.map_cell_m))
      sums[VoxelKeyOf(c.p, m.o.map_voxel_m)].Add(c.p, c.returns);
  } else {
    for (const Eigen::Vector3f& pf : frame.xyz_m)
      if (pf.allFinite()) {
        const Vector3d p = T * pf.cast<double>();
        sums[VoxelKeyOf(p, m.o.map_voxel_m)].Add(p);
      }
  }
  std::unordered_map<uint64_t, Vector3d> facing;
  if (m.faces() > 1) facing = FacingNormals(frame, T, m.o.map_voxel_m);
  std::vector<FramePart> parts;
  parts.reserve(sums.size());
  for (const auto& [k, add] : sums) {
    Voxel& v = m.voxels[k];
    const Vector3d normal = m.faces() > 1
                                ? FacingAt(facing, k, add.sum / add.count, T.translation())
                                : Vector3d::UnitZ();
    const int f = m.FaceFor(v, normal);
    v.faces[f].points.Add(add);
    v.faces[f].normal_sum += normal * add.count;
    m.touched.push_back(k);
    parts.push_back({k, f, add, normal * add.count});
  }
  if (m.o.map_window_frames <= 0) return;
  m.history.push_back(std::move(parts));
  while (m.history.size() > size_t(m.o.map_window_frames)) {
    for (const FramePart& old : m.history.front()) {
      Voxel& voxel = *m.voxels.Find(old.key);
      Face& face = voxel.faces[old.face];
      face.points.Subtract(old.points);
      face.normal_sum -= old.normal_sum;
      if (face.points.count == 0) face = Face{};
      bool empty = true;
      for (const Face& f : voxel.faces) empty = empty && f.points.count == 0;
      if (empty) m.voxels.Erase(old.key);
      m.touched.push_back(old.key);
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
  std::vector<Vector3d> pts;
  for (const CellMean& c : CellMeans(frame, Eigen::Isometry3d::Identity(), o.source_voxel_m))
    pts.push_back(c.p);
  if (pts.empty()) return result;
  // Each point's facing normal (sensor frame), from the frame's points in its voxel.
  std::vector<Vector3d> normals;
  if (impl_->faces() > 1) {
    const std::unordered_map<uint64_t, Vector3d> facing =
        FacingNormals(frame, Eigen::Isometry3d::Identity(), o.map_voxel_m);
    normals.reserve(pts.size());
    for (const Vector3d& p : pts)
      normals.push_back(FacingAt(facing, VoxelKeyOf(p, o.map_voxel_m), p, Vector3d::Zero()));
  }

  Eigen::Isometry3d T = guess;
  const double max_r2 = o.max_residual_m * o.max_residual_m;
  size_t inliers = 0;
  double sq = 0;
  // Each iteration's sums over the points, in chunks fixed whatever the
  // thread count and added in their order: the same fit on any machine.
  struct Sums {
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    size_t inliers = 0;
    double sq = 0;
  };
  auto add_correspondence = [&](size_t i, Sums& s) {  // reads T
    const Vector3d q = T * pts[i];
    const Distribution* match = nullptr;
    if (!o.search_neighbours) {
      match = impl_->Match(VoxelKeyOf(q, o.map_voxel_m),
                           normals.empty() ? Vector3d::UnitZ() : Vector3d(T.linear() * normals[i]));
    } else {
      const int64_t cx = int64_t(std::floor(q.x() / o.map_voxel_m)),
                    cy = int64_t(std::floor(q.y() / o.map_voxel_m)),
                    cz = int64_t(std::floor(q.z() / o.map_voxel_m));
      static constexpr int kFace[7][3] = {{0, 0, 0},  {1, 0, 0}, {-1, 0, 0}, {0, 1, 0},
                                          {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
      double best = INFINITY;
      for (const auto& d : kFace) {
        const Distributions* found =
            impl_->cache.Find(PackVoxelKey(cx + d[0], cy + d[1], cz + d[2]));
        if (found == nullptr) continue;
        for (int f = 0; f < found->n; ++f) {
          const double e = (q - found->d[f].mean).squaredNorm();
          if (e < best) {
            best = e;
            match = &found->d[f];
          }
        }
      }
    }
    if (match == nullptr) return;
    const Vector3d r = q - match->mean;
    if (r.squaredNorm() > max_r2) return;
    const Matrix3d& W = match->info;
    // J = [S I], S = -Skew(q - c) (rotation about the sensor c), so J^T W J
    // is [S^T W S, S^T W; W S, W] and J^T W r is [S^T W r; W r]: a third of
    // the multiplications of the 3x6 product. W is symmetric: S^T W = (W S)^T.
    const Matrix3d S = -Skew(q - T.translation());
    const Matrix3d WS = W * S;
    const Vector3d Wr = W * r;
    s.H.topLeftCorner<3, 3>() += S.transpose() * WS;
    s.H.topRightCorner<3, 3>() += WS.transpose();
    s.H.bottomLeftCorner<3, 3>() += WS;
    s.H.bottomRightCorner<3, 3>() += W;
    s.b.head<3>() += S.transpose() * Wr;
    s.b.tail<3>() += Wr;
    ++s.inliers;
    s.sq += r.squaredNorm();
  };
  constexpr size_t kChunks = 8;
  std::array<Sums, kChunks> chunk_sums;
  for (int it = 0; it < o.max_iterations; ++it) {
    tbb::parallel_for(size_t{0}, kChunks, [&](size_t chunk) {
      Sums s;
      for (size_t i = chunk * pts.size() / kChunks; i < (chunk + 1) * pts.size() / kChunks; ++i)
        add_correspondence(i, s);
      chunk_sums[chunk] = s;
    });
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    inliers = 0;
    sq = 0;
    for (const Sums& c : chunk_sums) H += c.H, b += c.b, inliers += c.inliers, sq += c.sq;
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
    r.map_faces = 1;   // and has no one sensor position to face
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

}  // namespace hazmap::reconstruction
