#include "processing/denoise.h"

#include "processing/neighbours.h"
#include "processing/voxel_key.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>

namespace hazmap {
namespace {

using Eigen::Vector3d;
using Eigen::Vector3f;

// One outer voxel's density grid with its halo: D^3 cells of inner size.
class DensityGrid {
 public:
  DensityGrid(int dim, double inner)
      : d_(dim), inner_(inner), a_(size_t(dim) * dim * dim), b_(a_.size()) {}

  void Reset(const Vector3d& origin) {
    origin_ = origin;
    std::fill(a_.begin(), a_.end(), 0.0f);
  }
  void Add(const Vector3f& p, float weight) {
    const Vector3d c = (p.cast<double>() - origin_) / inner_;
    const int x = int(std::floor(c.x())), y = int(std::floor(c.y())), z = int(std::floor(c.z()));
    if (x < 0 || y < 0 || z < 0 || x >= d_ || y >= d_ || z >= d_) return;
    a_[Index(x, y, z)] += weight;
  }
  // Separable Gaussian along x, y and z. Rows (fixed y, z) are contiguous, so
  // every pass runs over whole rows (vectorisable) and skips rows that are zero.
  void Smooth(const std::vector<float>& w) {
    const int r = int(w.size() / 2), d = d_;
    std::vector<uint8_t> live(size_t(d) * d), next(size_t(d) * d);  // per (z, y) row
    for (int z = 0; z < d; ++z)
      for (int y = 0; y < d; ++y) {
        const float* row = &a_[Index(0, y, z)];
        live[size_t(z) * d + y] = std::any_of(row, row + d, [](float v) { return v != 0.0f; });
      }
    // x: within each live row.
    std::fill(b_.begin(), b_.end(), 0.0f);
    for (int z = 0; z < d; ++z)
      for (int y = 0; y < d; ++y) {
        if (!live[size_t(z) * d + y]) continue;
        const float* in = &a_[Index(0, y, z)];
        float* out = &b_[Index(0, y, z)];
        for (int k = -r; k <= r; ++k) {
          const float wk = w[k + r];
          const int x0 = std::max(0, -k), x1 = std::min(d, d - k);
          for (int x = x0; x < x1; ++x) out[x] += wk * in[x + k];
        }
      }
    // y: row y gathers rows y-r..y+r of the same z.
    std::fill(a_.begin(), a_.end(), 0.0f);
    for (int z = 0; z < d; ++z)
      for (int y = 0; y < d; ++y) {
        bool any = false;
        float* out = &a_[Index(0, y, z)];
        for (int k = -r; k <= r; ++k) {
          const int q = y + k;
          if (q < 0 || q >= d || !live[size_t(z) * d + q]) continue;
          any = true;
          const float wk = w[k + r];
          const float* in = &b_[Index(0, q, z)];
          for (int x = 0; x < d; ++x) out[x] += wk * in[x];
        }
        next[size_t(z) * d + y] = any;
      }
    live.swap(next);
    // z: row (y, z) gathers rows of planes z-r..z+r.
    std::fill(b_.begin(), b_.end(), 0.0f);
    for (int z = 0; z < d; ++z)
      for (int y = 0; y < d; ++y) {
        float* out = &b_[Index(0, y, z)];
        for (int k = -r; k <= r; ++k) {
          const int q = z + k;
          if (q < 0 || q >= d || !live[size_t(q) * d + y]) continue;
          const float wk = w[k + r];
          const float* in = &a_[Index(0, y, q)];
          for (int x = 0; x < d; ++x) out[x] += wk * in[x];
        }
      }
    a_.swap(b_);
  }
  float Max(int lo, int hi) const {
    float m = 0;
    for (int z = lo; z < hi; ++z)
      for (int y = lo; y < hi; ++y)
        for (int x = lo; x < hi; ++x) m = std::max(m, a_[Index(x, y, z)]);
    return m;
  }
  // Trilinear sample at a world position (cell centres at +0.5).
  float Sample(const Vector3d& p) const {
    const Vector3d c = (p - origin_) / inner_ - Vector3d::Constant(0.5);
    const int x = int(std::floor(c.x())), y = int(std::floor(c.y())), z = int(std::floor(c.z()));
    if (x < 0 || y < 0 || z < 0 || x + 1 >= d_ || y + 1 >= d_ || z + 1 >= d_) return 0.0f;
    const float fx = float(c.x() - x), fy = float(c.y() - y), fz = float(c.z() - z);
    auto v = [&](int dx, int dy, int dz) { return a_[Index(x + dx, y + dy, z + dz)]; };
    const float c00 = v(0, 0, 0) * (1 - fx) + v(1, 0, 0) * fx;
    const float c10 = v(0, 1, 0) * (1 - fx) + v(1, 1, 0) * fx;
    const float c01 = v(0, 0, 1) * (1 - fx) + v(1, 0, 1) * fx;
    const float c11 = v(0, 1, 1) * (1 - fx) + v(1, 1, 1) * fx;
    return (c00 * (1 - fy) + c10 * fy) * (1 - fz) + (c01 * (1 - fy) + c11 * fy) * fz;
  }

 private:
  size_t Index(int x, int y, int z) const { return (size_t(z) * d_ + y) * d_ + x; }
  int d_;
  double inner_;
  Vector3d origin_ = Vector3d::Zero();
  std::vector<float> a_, b_;
};

}  // namespace

Result<DenoiseStats> DenoiseByDensityGradient(PointCloud& cloud, const DenoiseOptions& o,
                                              const Interrupter& interrupter) {
  const int cells = int(std::lround(o.outer_voxel_m / o.inner_voxel_m));
  if (!(o.inner_voxel_m > 0) || cells < 4 ||
      std::abs(cells * o.inner_voxel_m - o.outer_voxel_m) > 1e-9)
    return InvalidArgument("denoise: outer_voxel_m must be a multiple (>= 4) of inner_voxel_m");
  if (o.gaussian_window < 3 || o.gaussian_window % 2 == 0 || !(o.gaussian_sigma_cells > 0))
    return InvalidArgument("denoise: gaussian_window must be odd and >= 3, sigma > 0");
  if (!(o.target_density_pts_cm3 > 0) || o.max_iterations < 1 || !(o.step_scale_m > 0) ||
      !(o.max_step_m > 0) || !(o.max_shift_m > 0))
    return InvalidArgument("denoise: positive target density, steps and iterations");
  HAZMAP_RETURN_IF_ERROR(CheckVoxelKeyRange(cloud, o.outer_voxel_m, "denoise"));
  DenoiseStats stats;
  stats.points = cloud.size();
  if (cloud.size() == 0) return stats;

  const PointBuckets outer(cloud, o.outer_voxel_m);
  stats.outer_voxels = outer.keys.size();
  const int halo = o.gaussian_window / 2;
  const int dim = cells + 2 * halo;
  std::vector<float> kernel(o.gaussian_window);
  float sum = 0;
  for (int k = 0; k < o.gaussian_window; ++k) {
    const double x = k - halo;
    kernel[k] = float(std::exp(-0.5 * x * x / (o.gaussian_sigma_cells * o.gaussian_sigma_cells)));
    sum += kernel[k];
  }
  for (float& w : kernel) w /= sum;

  auto weight = [&](uint32_t j) { return cloud.count.empty() ? 1.0f : float(cloud.count[j]); };
  // Density cells hold returns per cell; per cm^3 at the inner voxel size.
  const double per_cm3 = 1e-6 / std::pow(o.inner_voxel_m, 3);
  std::vector<Vector3f> out = cloud.xyz_m;
  std::vector<float> shift(cloud.size(), 0.0f);
  std::atomic<bool> cancelled{false};
  std::atomic<size_t> done{0};
  std::mutex progress_mutex;
  const double h = 0.5 * o.inner_voxel_m;  // gradient by central differences
  tbb::parallel_for(tbb::blocked_range<size_t>(0, outer.keys.size(), 8), [&](const auto& range) {
    if (cancelled || interrupter.cancelled()) {
      cancelled = true;
      return;
    }
    DensityGrid grid(dim, o.inner_voxel_m);
    for (size_t r = range.begin(); r != range.end(); ++r) {
      int64_t kx, ky, kz;
      UnpackVoxelKey(outer.keys[r], &kx, &ky, &kz);
      const Vector3d origin = Vector3d(double(kx), double(ky), double(kz)) * o.outer_voxel_m -
                              Vector3d::Constant(halo * o.inner_voxel_m);
      grid.Reset(origin);
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx)
            if (const auto* pts = outer.Find(kx + dx, ky + dy, kz + dz))
              for (uint32_t j : *pts) grid.Add(cloud.xyz_m[j], weight(j));
      grid.Smooth(kernel);
      const float peak = grid.Max(halo, halo + cells);
      if (!(peak > 0)) continue;
      const float inv_peak = 1.0f / peak;
      for (uint32_t i : outer.cells.at(outer.keys[r])) {
        const Vector3d start = cloud.xyz_m[i].cast<double>();
        Vector3d p = start;
        // The gradient where the point starts gives its path: a line search
        // along it, so points move across the surface, not along it (clumping).
        double rho = grid.Sample(p);
        const Vector3d g((grid.Sample(p + Vector3d(h, 0, 0)) - grid.Sample(p - Vector3d(h, 0, 0))),
                         (grid.Sample(p + Vector3d(0, h, 0)) - grid.Sample(p - Vector3d(0, h, 0))),
                         (grid.Sample(p + Vector3d(0, 0, h)) - grid.Sample(p - Vector3d(0, 0, h))));
        // Across the surface only: on a ridge (a surface), the density's
        // curvature is strongly negative across it and flat along it. The
        // gradient's part along the surface comes from uneven sampling
        // (returns pile up where frames overlap) and would clump points; off
        // a ridge (edges, corners) the gradient pulls points together too.
        Vector3d dir = g;
        if (o.across_surface_only) {
          Eigen::Matrix3d H;
          auto at = [&](const Vector3d& d) { return double(grid.Sample(p + d)); };
          const Vector3d e[3] = {Vector3d(h, 0, 0), Vector3d(0, h, 0), Vector3d(0, 0, h)};
          for (int a = 0; a < 3; ++a) {
            H(a, a) = at(e[a]) - 2 * rho + at(-e[a]);
            for (int b = a + 1; b < 3; ++b)
              H(a, b) = H(b, a) =
                  0.25 * (at(e[a] + e[b]) - at(e[a] - e[b]) - at(e[b] - e[a]) + at(-e[a] - e[b]));
          }
          const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(H);
          const Vector3d l = eig.eigenvalues();  // ascending
          if (eig.info() == Eigen::Success && l(0) < 0 && -l(0) > 2 * std::abs(l(1))) {
            const Vector3d n = eig.eigenvectors().col(0);
            dir = n * n.dot(g);
          } else {
            dir = Vector3d::Zero();  // an edge, a corner, or no surface: left as it is
          }
        }
        const double gn = dir.norm();
        for (int it = 0; it < o.max_iterations && gn > 1e-12; ++it) {
          if (rho * per_cm3 >= o.target_density_pts_cm3) break;
          const double step =
              std::min(o.max_step_m, o.step_scale_m / std::max(rho * inv_peak, 1e-3));
          const Vector3d next = p + dir / gn * step;
          const double rho_next = grid.Sample(next);
          if (rho_next <= rho) break;  // past the ridge
          if ((next - start).norm() > o.max_shift_m) break;
          p = next;
          rho = rho_next;
        }
        out[i] = p.cast<float>();
        shift[i] = float((p - start).norm());
      }
    }
    const size_t n = done += range.size();
    std::lock_guard<std::mutex> lock(progress_mutex);
    interrupter.progress(double(n) / outer.keys.size(), std::to_string(n) + " voxels");
  });
  if (cancelled) return Cancelled("denoising cancelled");
  double total = 0;
  for (float s : shift) {
    total += s;
    stats.moved += s > 0;
  }
  stats.mean_shift_m = total / cloud.size();
  cloud.xyz_m = std::move(out);
  return stats;
}

Result<OutlierStats> RemoveStatisticalOutliers(PointCloud& cloud, const OutlierOptions& o,
                                               const Interrupter& interrupter) {
  if (o.k < 1 || o.k > 256 || !(o.std_ratio > 0) || !(o.search_radius_m > 0))
    return InvalidArgument("outliers: k in [1, 256], std_ratio > 0, search_radius_m > 0");
  OutlierStats stats;
  stats.points = cloud.size();
  if (cloud.size() < 2) return stats;
  // Mean distance to the k nearest, the missing ones counted at the radius.
  std::vector<float> mean_dist(cloud.size());
  HAZMAP_RETURN_IF_ERROR(VisitKNearest(cloud, {o.k, o.search_radius_m}, interrupter,
                                       [&](uint32_t i, std::span<const Neighbour> nearest) {
                                         double s =
                                             double(o.k - int(nearest.size())) * o.search_radius_m;
                                         for (const Neighbour& n : nearest) s += std::sqrt(n.d2_m2);
                                         mean_dist[i] = float(s / o.k);
                                       }));
  double sum = 0, sum2 = 0;
  for (float m : mean_dist) sum += m, sum2 += double(m) * m;
  const double mean = sum / cloud.size();
  const double sd = std::sqrt(std::max(0.0, sum2 / cloud.size() - mean * mean));
  stats.threshold_m = mean + o.std_ratio * sd;
  PointCloud kept;
  const bool with_i = cloud.has_intensity(), with_t = cloud.has_time(),
             with_n = !cloud.count.empty();
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (mean_dist[i] > stats.threshold_m) {
      ++stats.removed;
      continue;
    }
    kept.xyz_m.push_back(cloud.xyz_m[i]);
    if (with_i) kept.intensity.push_back(cloud.intensity[i]);
    if (with_t) kept.t_s.push_back(cloud.t_s[i]);
    if (with_n) kept.count.push_back(cloud.count[i]);
  }
  cloud = std::move(kept);
  interrupter.progress(1.0, std::to_string(stats.removed) + " outliers removed");
  return stats;
}

}  // namespace hazmap
