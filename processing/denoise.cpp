#include "processing/denoise.h"

#include "processing/neighbours.h"
#include "processing/voxel_key.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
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
// Rows (fixed y, z) are contiguous; the grid keeps which rows hold anything,
// so smoothing, clearing and the peak cost per occupied row, not per cell
// (a surface fills a few percent of an outer voxel's rows).
class DensityGrid {
 public:
  DensityGrid(int dim, double inner)
      : d_(dim),
        inner_(inner),
        a_(size_t(dim) * dim * dim, 0.0f),
        b_(a_.size(), 0.0f),
        listed_(size_t(dim) * dim, 0) {}

  // Empties the grid (the rows the last smoothing wrote) and moves it.
  void Reset(const Vector3d& origin) {
    origin_ = origin;
    lo_ = origin.cast<float>() - Eigen::Vector3f::Constant(float(inner_));  // a margin for rounding
    hi_ = (origin + Vector3d::Constant(d_ * inner_)).cast<float>() +
          Eigen::Vector3f::Constant(float(inner_));
    for (int row : rows_) ClearRow(a_, row), listed_[size_t(row)] = 0;
    rows_.clear();
  }
  // Adds a return where p is; points outside the grid are ignored.
  void Add(const Vector3f& p, float weight) {
    if ((p.array() < lo_.array()).any() || (p.array() >= hi_.array()).any()) return;
    const Vector3d c = (p.cast<double>() - origin_) / inner_;
    const int x = int(std::floor(c.x())), y = int(std::floor(c.y())), z = int(std::floor(c.z()));
    if (x < 0 || y < 0 || z < 0 || x >= d_ || y >= d_ || z >= d_) return;
    a_[Index(x, y, z)] += weight;
    const int row = z * d_ + y;
    if (!listed_[size_t(row)]) listed_[size_t(row)] = 1, rows_.push_back(row);
  }
  // Separable Gaussian along x, y and z, each pass over the rows its input
  // reaches. Every buffer is zero outside the rows listed for it.
  void Smooth(const std::vector<float>& w) {
    const int r = int(w.size() / 2), d = d_;
    for (int row : rows_) listed_[size_t(row)] = 0;
    // x: within each live row, a_ -> b_.
    for (int row : rows_) {
      const float* in = &a_[size_t(row) * d];
      float* out = &b_[size_t(row) * d];
      for (int k = -r; k <= r; ++k) {
        const float wk = w[size_t(k + r)];
        const int x0 = std::max(0, -k), x1 = std::min(d, d - k);
        for (int x = x0; x < x1; ++x) out[x] += wk * in[x + k];
      }
    }
    for (int row : rows_) ClearRow(a_, row);
    // y: row (y, z) gathers rows y-r..y+r of the same z, b_ -> a_.
    Pass(w, 1, b_, a_);
    // z: row (y, z) gathers rows of planes z-r..z+r, a_ -> b_.
    Pass(w, d, a_, b_);
    a_.swap(b_);
  }
  // The highest density in the cube [lo, hi)^3 of cells.
  float Max(int lo, int hi) const {
    float m = 0, lanes[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int row : rows_) {
      const int z = row / d_, y = row % d_;
      if (z < lo || z >= hi || y < lo || y >= hi) continue;
      const float* v = &a_[size_t(row) * d_];
      int x = lo;
      for (; x + 8 <= hi; x += 8)  // eight lanes: the compiler vectorises this
        for (int j = 0; j < 8; ++j) lanes[j] = v[x + j] > lanes[j] ? v[x + j] : lanes[j];
      for (; x < hi; ++x) m = v[x] > m ? v[x] : m;
    }
    for (float l : lanes) m = l > m ? l : m;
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
  void ClearRow(std::vector<float>& g, int row) const {
    std::fill_n(g.begin() + ptrdiff_t(row) * d_, d_, 0.0f);
  }
  // One separable pass along the axis whose neighbouring rows are `stride`
  // rows apart: the live rows of `in` spread into `out`; then `in` is cleared
  // and the rows written become the live ones.
  void Pass(const std::vector<float>& w, int stride, std::vector<float>& in,
            std::vector<float>& out) {
    const int r = int(w.size() / 2), d = d_;
    next_rows_.clear();
    for (int row : rows_)
      for (int k = -r; k <= r; ++k) {
        // Row `row` feeds the output rows `row - k * stride` within the grid.
        const int along = stride == 1 ? row % d : row / d;
        if (along - k < 0 || along - k >= d) continue;
        const int target = row - k * stride;
        if (!listed_[size_t(target)]) listed_[size_t(target)] = 1, next_rows_.push_back(target);
        const float wk = w[size_t(k + r)];
        const float* src = &in[size_t(row) * d];
        float* dst = &out[size_t(target) * d];
        for (int x = 0; x < d; ++x) dst[x] += wk * src[x];
      }
    for (int row : rows_) ClearRow(in, row);
    for (int row : next_rows_) listed_[size_t(row)] = 0;
    rows_.swap(next_rows_);
  }

  int d_;
  double inner_;
  Vector3d origin_ = Vector3d::Zero();
  Vector3f lo_, hi_;  // a box a little larger than the grid, for a quick test in Add
  std::vector<float> a_, b_;
  // Per row (y, z): already in the list being built (rows_ by Add, next_rows_
  // by Pass); all zero between those.
  std::vector<uint8_t> listed_;
  std::vector<int> rows_, next_rows_;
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
  if (!(o.ridge_ratio >= 1)) return InvalidArgument("denoise: ridge_ratio must be >= 1");
  HAZMAP_RETURN_IF_ERROR(CheckVoxelKeyRange(cloud, o.outer_voxel_m, "denoise"));
  DenoiseStats stats;
  stats.points = cloud.size();
  if (cloud.size() == 0) return stats;

  const CellIndex outer(cloud.xyz_m, o.outer_voxel_m);
  stats.outer_voxels = outer.cells();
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

  // The returns each point stands for, in the outer voxels' order.
  std::vector<float> weight_sorted(cloud.size(), 1.0f);
  if (!cloud.count.empty())
    for (size_t s = 0; s < cloud.size(); ++s)
      weight_sorted[s] = float(cloud.count[outer.index()[s]]);
  // Density cells hold returns per cell; per cm^3 at the inner voxel size.
  const double per_cm3 = 1e-6 / std::pow(o.inner_voxel_m, 3);
  std::vector<Vector3f> out = cloud.xyz_m;
  std::vector<float> shift(cloud.size(), 0.0f);
  std::atomic<bool> cancelled{false};
  std::atomic<size_t> done{0};
  std::mutex progress_mutex;
  const double h = 0.5 * o.inner_voxel_m;  // gradient by central differences
  // One grid per thread, reused: a fresh one is 2 MB of zeroed pages.
  tbb::enumerable_thread_specific<DensityGrid> grids(dim, o.inner_voxel_m);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, outer.cells(), 8), [&](const auto& range) {
    if (cancelled || interrupter.cancelled()) {
      cancelled = true;
      return;
    }
    DensityGrid& grid = grids.local();
    for (size_t r = range.begin(); r != range.end(); ++r) {
      int64_t kx, ky, kz;
      UnpackVoxelKey(outer.key(r), &kx, &ky, &kz);
      const Vector3d origin = Vector3d(double(kx), double(ky), double(kz)) * o.outer_voxel_m -
                              Vector3d::Constant(halo * o.inner_voxel_m);
      grid.Reset(origin);
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx)
            if (const int64_t c = outer.Find(PackVoxelKey(kx + dx, ky + dy, kz + dz)); c >= 0)
              for (uint32_t s = outer.begin(size_t(c)); s != outer.end(size_t(c)); ++s)
                grid.Add(Vector3f(outer.x()[s], outer.y()[s], outer.z()[s]), weight_sorted[s]);
      grid.Smooth(kernel);
      const float peak = grid.Max(halo, halo + cells);
      if (!(peak > 0)) continue;
      const float inv_peak = 1.0f / peak;
      for (uint32_t s = outer.begin(r); s != outer.end(r); ++s) {
        const uint32_t i = outer.index()[s];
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
          Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
          eig.computeDirect(H);                  // closed form for 3x3
          const Vector3d l = eig.eigenvalues();  // ascending
          if (eig.info() == Eigen::Success && l(0) < 0 && -l(0) > o.ridge_ratio * std::abs(l(1))) {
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
    interrupter.progress(double(n) / double(outer.cells()), std::to_string(n) + " voxels");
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
