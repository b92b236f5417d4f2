#include "processing/reconstruction/denoise.h"

#include "processing/reconstruction/denoise_kernels.h"

#include "processing/core/huge_pages.h"
#include "processing/core/simd_clones.h"
#include "processing/core/voxel_key.h"
#include "processing/spatial/cell_index.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <type_traits>

namespace hazmap::reconstruction {
namespace detail {

size_t FilterInBox(const spatial::CellIndex& bricks, const float* w, const RunsAround& around,
                   const Vector3f& lo, const Vector3f& hi, float* ox, float* oy, float* oz,
                   float* ow) {
  const float *x = bricks.x(), *y = bricks.y(), *z = bricks.z();
  size_t n = 0;
  for (int r = 0; r < around.count; ++r)
    for (uint32_t j = around.first[r]; j != around.last[r]; ++j) {
      // Without branches: each written, kept if inside.
      ox[n] = x[j], oy[n] = y[j], oz[n] = z[j], ow[n] = w[j];
      n += (x[j] >= lo.x()) & (x[j] <= hi.x()) & (y[j] >= lo.y()) & (y[j] <= hi.y()) &
           (z[j] >= lo.z()) & (z[j] <= hi.z());
    }
  return n;
}

}  // namespace detail

namespace {

using namespace detail;

// Sums over the points q of the window around p of e = w exp(-|d|^2 / 2 s^2),
// d = q - p, one per lane: e in sums[0]; with kDerivatives also e d (1-3)
// and e d d^T (4-9: xx, xy, xz, yy, yz, zz). The first block sets the sums:
// zeroing them beforehand was a string store, 7 % of the field's time.
template <bool kDerivatives>
__attribute__((always_inline)) inline void SumOverWindow(const Near& n, const Vector3f& p,
                                                         const Kernel& k,
                                                         float (&sums)[10][kLanes]) {
  constexpr int kSums = kDerivatives ? 10 : 1;
  const float px = p.x(), py = p.y(), pz = p.z(), half = k.half_m, c = k.inv_2s2;
  const size_t m = n.size;
  auto block = [&](size_t j, auto first) {
    for (int l = 0; l < kLanes; ++l) {
      const float dx = n.x[j + l] - px, dy = n.y[j + l] - py, dz = n.z[j + l] - pz;
      // Outside the window the exponent is 0, within it below 87 checked.
      const float in = InWindow(dx, dy, dz, half);
      const float e = in * n.w[j + l] * ExpNegative((dx * dx + dy * dy + dz * dz) * c * in);
      const float ex = e * dx, ey = e * dy, ez = e * dz;
      const float v[10] = {e, ex, ey, ez, ex * dx, ex * dy, ex * dz, ey * dy, ey * dz, ez * dz};
      for (int i = 0; i < kSums; ++i) {
        if constexpr (decltype(first)::value)
          sums[i][l] = v[i];
        else
          sums[i][l] += v[i];
      }
    }
  };
  if (m == 0) {
    for (int i = 0; i < kSums; ++i) std::fill(sums[i], sums[i] + kLanes, 0.0f);
    return;
  }
  block(0, std::true_type{});
  for (size_t j = kLanes; j < m; j += kLanes) block(j, std::false_type{});
}

double LaneTotal(const float (&v)[kLanes]) {
  double s = 0;
  for (float x : v) s += x;
  return s;
}

// The window's totals at p, in metres: those of SumOverWindow's lane sums.
using WindowTotals = void (*)(const Near& n, const Vector3f& p, const Kernel& k, double (&t)[10]);

template <bool kDerivatives>
HAZMAP_SIMD_CLONES void TotalsOverWindow(const Near& n, const Vector3f& p, const Kernel& k,
                                         double (&t)[10]) {
  float sums[10][kLanes];
  SumOverWindow<kDerivatives>(n, p, k, sums);
  for (int i = 0; i < (kDerivatives ? 10 : 1); ++i) t[i] = LaneTotal(sums[i]);
}

WindowTotals ChooseTotals(bool derivatives) {
  if (UseAvx512())
    return derivatives ? TotalsOverWindowAvx512<true> : TotalsOverWindowAvx512<false>;
  return derivatives ? TotalsOverWindow<true> : TotalsOverWindow<false>;
}

// The two functions below run most of the denoiser's time.

Field FieldAt(const Near& n, const Vector3f& p, const Kernel& k) {
  const WindowTotals totals = ChooseTotals(true);
  double t[10];
  totals(n, p, k, t);
  Field f;
  f.rho = t[0] * k.norm;
  f.grad = Vector3d(t[1], t[2], t[3]) * (k.inv_s2 * k.norm);
  f.hess << t[4], t[5], t[6], t[5], t[7], t[8], t[6], t[8], t[9];
  f.hess = (f.hess * k.inv_s2 - Matrix3d::Identity() * t[0]) * (k.inv_s2 * k.norm);
  return f;
}

double DensityAt(const Near& n, const Vector3f& p, const Kernel& k) {
  const WindowTotals total = ChooseTotals(false);
  double t[10];
  total(n, p, k, t);
  return t[0] * k.norm;
}

// Across the surface only: on a ridge (a surface) the density's curvature is
// strongly negative across it and flat along it. The gradient's part along
// the surface comes from uneven sampling (returns pile up where frames
// overlap) and would clump points; off a ridge (edges, corners) the gradient
// pulls points together too. Writes the unit direction to move in of each
// point of the batch, or zero (an edge, a corner, no surface: left as it is).
//
// A ridge: the Hessian's smallest eigenvalue l0 negative and -l0 > ratio |l1|,
// l1 the next one; the direction is along l0's eigenvector. Without
// trigonometry, where Eigen's closed form spends most of its time: l0 by
// Newton's method on the characteristic polynomial from a bound below it,
// where the polynomial is concave, so the steps approach l0 without passing
// it; l1 from the quadratic left; the eigenvector as the longest cross product
// of two rows of h - l0 I (on a ridge l0 is well apart from l1).
HAZMAP_SIMD_CLONES void RidgeDirections(const FieldBatch& in, double ratio,
                                        float (&dir)[3][FieldBatch::kSize]) {
  constexpr int L = FieldBatch::kSize;
  double l[L], c2[L], c1[L], c0[L], scale[L];
  bool valid[L], active[L];  // valid: a point of the batch, its Hessian finite and not zero
  for (int i = 0; i < L; ++i) {
    const double a = in.h[0][i], d = in.h[1][i], f = in.h[2][i], b = in.h[3][i], e = in.h[4][i],
                 c = in.h[5][i];
    // det(l I - h) = l^3 - c2 l^2 + c1 l - c0.
    c2[i] = a + b + c;
    c1[i] = a * b + a * c + b * c - d * d - e * e - f * f;
    c0[i] = a * (b * c - e * e) - d * (d * c - e * f) + f * (d * e - b * f);
    scale[i] = std::abs(a) + std::abs(b) + std::abs(c) + std::abs(d) + std::abs(e) + std::abs(f);
    // No eigenvalue lies farther from their mean m than sqrt(2/3 |h - m I|^2):
    // the start, l0 itself when l1 = l2, as on a flat ridge.
    const double m = c2[i] / 3;
    const double spread =
        (a - m) * (a - m) + (b - m) * (b - m) + (c - m) * (c - m) + 2 * (d * d + e * e + f * f);
    l[i] = m - std::sqrt(2.0 / 3.0 * spread);
    valid[i] = (i < in.size) & (scale[i] > 0) & (scale[i] <= 1e300);  // false for NaN
    active[i] = valid[i];
  }
  for (int it = 0; it < 64; ++it) {
    bool any = false;
    for (int i = 0; i < L; ++i) {
      const double li = l[i];
      const double p = ((li - c2[i]) * li + c1[i]) * li - c0[i],
                   dp = (3 * li - 2 * c2[i]) * li + c1[i];
      const bool go = active[i] & (p < 0) & (dp > 0);  // else at l0 (or a double root)
      const double step = go ? p / dp : 0.0;
      l[i] = li - step;
      active[i] = go & (-step > 1e-13 * scale[i]);
      any |= active[i];
    }
    if (!any) break;
  }
  for (int i = 0; i < L; ++i) {
    const double a = in.h[0][i], d = in.h[1][i], f = in.h[2][i], b = in.h[3][i], e = in.h[4][i],
                 c = in.h[5][i], li = l[i];
    const double beta = li - c2[i], gamma = c1[i] + li * beta;  // l^2 + beta l + gamma
    const double l1 = 0.5 * (-beta - std::sqrt(std::max(0.0, beta * beta - 4 * gamma)));
    const bool ridge = valid[i] & (li < 0) & (-li > ratio * std::abs(l1));
    // Rows of h - l0 I and their cross products.
    const double r0[3] = {a - li, d, f}, r1[3] = {d, b - li, e}, r2[3] = {f, e, c - li};
    auto cross = [](const double* u, const double* v, double* w) {
      w[0] = u[1] * v[2] - u[2] * v[1], w[1] = u[2] * v[0] - u[0] * v[2],
      w[2] = u[0] * v[1] - u[1] * v[0];
    };
    double x01[3], x02[3], x12[3];
    cross(r0, r1, x01), cross(r0, r2, x02), cross(r1, r2, x12);
    const double n01 = x01[0] * x01[0] + x01[1] * x01[1] + x01[2] * x01[2],
                 n02 = x02[0] * x02[0] + x02[1] * x02[1] + x02[2] * x02[2],
                 n12 = x12[0] * x12[0] + x12[1] * x12[1] + x12[2] * x12[2];
    const bool use02 = n02 > n01, use12 = n12 > std::max(n01, n02);
    double n[3], best = n01;
    for (int k = 0; k < 3; ++k) n[k] = x01[k];
    for (int k = 0; k < 3; ++k) n[k] = use02 ? x02[k] : n[k];
    best = use02 ? n02 : best;
    for (int k = 0; k < 3; ++k) n[k] = use12 ? x12[k] : n[k];
    best = use12 ? n12 : best;
    // The gradient's part along the unit normal n / |n|: n (n.g) / |n|^2.
    const double along =
        (n[0] * in.g[0][i] + n[1] * in.g[1][i] + n[2] * in.g[2][i]) / (best > 0 ? best : 1.0);
    double v[3];
    for (int k = 0; k < 3; ++k) v[k] = n[k] * along;
    const double norm = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    const bool move = ridge & (best > 0) & (norm > 1e-12);
    for (int k = 0; k < 3; ++k) dir[k][i] = move ? float(v[k] / norm) : 0.0f;
  }
}

// The plain gradient's direction, without the test above.
Vector3f GradientDirection(const Field& f) {
  const double norm = f.grad.norm();
  return norm > 1e-12 ? Vector3f((f.grad / norm).cast<float>()) : Vector3f::Zero();
}

void ClimbSideBySide(const PathModel* path, const float* rho0, const Climber* climbers, size_t n,
                     const ClimbRule& rule, double* t) {
  constexpr int kSideBySide = 8;
  struct Climb {
    size_t i;
    int steps;
    double t, rho;
  } climbing[kSideBySide];
  int now = 0;  // paths in climbing
  for (size_t next = 0; now > 0 || next < n;) {
    for (; now < kSideBySide && next < n; ++next, ++now)
      climbing[now] = {next, 0, 0.0, double(rho0[climbers[next].first])};
    for (int l = 0; l < now;) {
      Climb& c = climbing[l];
      const uint32_t q = climbers[c.i].first;
      bool stop = c.steps == rule.max_steps || c.rho >= rule.target_rho;
      if (!stop) {
        const double step =
            std::min(rule.max_step_m, rule.step_scale_m / std::max(c.rho * rule.inv_peak, 1e-3));
        const double rho_next =
            c.t + step > rule.max_shift_m ? 0.0 : path[q].DensityAt(rho0[q], c.t + step);
        stop = !(rho_next > c.rho);  // too far, or past the ridge
        if (!stop) c.t += step, c.rho = rho_next, ++c.steps;
      }
      if (stop) {
        t[c.i] = c.t;
        c = climbing[--now];  // the last in its place
      } else {
        ++l;
      }
    }
  }
}

// The Gaussian kernel of the options, in the sums' units.
Kernel KernelOf(const DenoiseOptions& o) {
  const int halo = o.gaussian_window / 2;
  Kernel kernel;
  const double sigma_m = o.gaussian_sigma_cells * o.inner_voxel_m;
  kernel.inv_2s2 = float(0.5 / (sigma_m * sigma_m));
  kernel.inv_s2 = 1.0 / (sigma_m * sigma_m);
  kernel.half_m = float((halo + 0.5) * o.inner_voxel_m);
  kernel.log2_scale = float(std::sqrt(0.5 * std::log2(std::exp(1.0))) / sigma_m);
  double sum = 0;
  for (int k = -halo; k <= halo; ++k)
    sum += std::exp(-0.5 * k * k / (o.gaussian_sigma_cells * o.gaussian_sigma_cells));
  kernel.norm = 1.0 / (sum * sum * sum);
  return kernel;
}

// The returns each point stands for, in the bricks' order, padded for the
// runs' last lane blocks.
HugePageVector<float> WeightsInBrickOrder(const PointCloud& cloud,
                                          const spatial::CellIndex& bricks) {
  const size_t n = cloud.size();
  HugePageVector<float> weight(n + spatial::CellIndex::kRunPadding, 1.0f);
  if (!cloud.count.empty())
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 14), [&](const auto& r) {
      for (size_t s = r.begin(); s != r.end(); ++s)
        weight[s] = float(cloud.count[bricks.index()[s]]);
    });
  return weight;
}

// The runs around every brick, by sweeps through the bricks in key order.
// Sweeping each outer voxel's bricks apart restarted the cursors with every
// voxel and moved them far at every row of its bricks.
HugePageVector<RunsAround> RunsAroundBricks(const spatial::CellIndex& bricks) {
  const size_t nb = bricks.cells();
  HugePageVector<RunsAround> around(nb);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, nb, 1 << 12), [&](const auto& r) {
    spatial::CellIndex::Sweep sweep(bricks, 1);
    uint32_t first[25], last[25];
    for (size_t b = r.begin(); b != r.end(); ++b) {
      RunsAround& a = around[b];
      a.count = sweep.Runs(b, first, last);
      std::copy(first, first + a.count, a.first), std::copy(last, last + a.count, a.last);
    }
  });
  return around;
}

// Bricks grouped by outer voxel, the unit of work and of normalisation.
struct OuterVoxels {
  HugePageVector<uint64_t> by_outer;  // (voxel number) << 32 | brick, by voxel
  std::vector<uint32_t> start;        // voxel g's: by_outer[start[g], start[g + 1])
  size_t size() const { return start.size() - 1; }
};

// Each brick's outer voxel numbered densely in their box, above the brick,
// and sorted by it (a radix sort); a box too large to number densely (a
// stray point far away) ranks the voxels' keys instead.
OuterVoxels GroupByOuterVoxel(const spatial::CellIndex& bricks, int64_t per_outer) {
  const size_t nb = bricks.cells();
  auto outer_of = [&](size_t b) {
    int64_t bx, by, bz;
    UnpackVoxelKey(bricks.key(b), &bx, &by, &bz);
    return std::array<int64_t, 3>{FloorDiv(bx, per_outer), FloorDiv(by, per_outer),
                                  FloorDiv(bz, per_outer)};
  };
  int64_t brick_lo[3], brick_hi[3];  // the bricks' box, and from it the voxels'
  UnpackVoxelKey(bricks.key(0), &brick_lo[0], &brick_lo[1], &brick_lo[2]);
  std::copy(brick_lo, brick_lo + 3, brick_hi);
  for (size_t b = 1; b < nb; ++b) {
    int64_t v[3];
    UnpackVoxelKey(bricks.key(b), &v[0], &v[1], &v[2]);
    for (int a = 0; a < 3; ++a)
      brick_lo[a] = std::min(brick_lo[a], v[a]), brick_hi[a] = std::max(brick_hi[a], v[a]);
  }
  int64_t outer_lo[3], outer_n[3];
  double outer_span = 1;
  for (int a = 0; a < 3; ++a) {
    outer_lo[a] = FloorDiv(brick_lo[a], per_outer);
    outer_n[a] = FloorDiv(brick_hi[a], per_outer) - outer_lo[a] + 1;
    outer_span *= double(outer_n[a]);
  }
  OuterVoxels out;
  HugePageVector<uint64_t>& by_outer = out.by_outer;
  by_outer.resize(nb);
  if (outer_span < 0x1p32) {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nb, 1 << 12), [&](const auto& r) {
      for (size_t b = r.begin(); b != r.end(); ++b) {
        const std::array<int64_t, 3> v = outer_of(b);
        const uint64_t number =
            (uint64_t(v[2] - outer_lo[2]) * uint64_t(outer_n[1]) + uint64_t(v[1] - outer_lo[1])) *
                uint64_t(outer_n[0]) +
            uint64_t(v[0] - outer_lo[0]);
        by_outer[b] = number << 32 | b;
      }
    });
    int bits = 0;
    while (std::ldexp(1.0, bits) < outer_span) ++bits;
    spatial::SortByNumber(by_outer, bits);
  } else {  // a box too large to number densely (a stray point far away): rank the keys
    HugePageVector<std::pair<uint64_t, uint32_t>> keyed(nb);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nb, 1 << 12), [&](const auto& r) {
      for (size_t b = r.begin(); b != r.end(); ++b) {
        const std::array<int64_t, 3> v = outer_of(b);
        keyed[b] = {PackVoxelKey(v[0], v[1], v[2]), uint32_t(b)};
      }
    });
    tbb::parallel_sort(keyed.begin(), keyed.end());
    uint64_t rank = 0;
    for (size_t j = 0; j < nb; ++j) {
      rank += j > 0 && keyed[j].first != keyed[j - 1].first;
      by_outer[j] = rank << 32 | keyed[j].second;
    }
  }
  for (size_t g = 0; g < nb; ++g)
    if (g == 0 || by_outer[g] >> 32 != by_outer[g - 1] >> 32) out.start.push_back(uint32_t(g));
  out.start.push_back(uint32_t(nb));
  return out;
}

// What the work on every outer voxel reads.
struct OuterVoxelWork {
  const DenoiseOptions& o;
  const Kernel& kernel;
  const spatial::CellIndex& bricks;
  const float* weight;       // per slot of bricks, padded
  const RunsAround* around;  // per brick
  const uint64_t* by_outer;  // OuterVoxels::by_outer
  double brick_m;
  double per_cm3;  // returns per inner voxel -> per cm^3
};

// Per thread: the gathers around a brick, the field where the points of an
// outer voxel start, and the points moved.
struct Work {
  Near part;                        // the candidates of one of a brick's octants
  std::vector<uint8_t> octant;      // of each point of a brick
  std::vector<uint32_t> by_octant;  // a brick's slots, octant by octant, in order
  std::vector<float> rho0;
  std::vector<Vector3f> dir;
  std::vector<PathModel> path;                       // where dir is not zero
  std::vector<Climber> climbers;                     // (q, slot) where dir is not zero
  std::vector<double> climbed;                       // how far each climbs
  std::vector<std::pair<uint32_t, Vector3f>> moved;  // applied once every voxel is done
  uint64_t shift_um = 0;  // summed in whole micrometres: the same in any order
  FieldBatch batch;       // points waiting for their directions

  void FlushBatch(double ridge_ratio) {
    if (batch.size == 0) return;
    float d[3][FieldBatch::kSize];
    (UseAvx512() ? RidgeDirectionsAvx512 : RidgeDirections)(batch, ridge_ratio, d);
    for (int i = 0; i < batch.size; ++i) {
      const uint32_t q = batch.q[i];
      dir[q] = Vector3f(d[0][i], d[1][i], d[2][i]);
      if (dir[q].isZero()) continue;
      Matrix3d hess;
      hess << batch.h[0][i], batch.h[1][i], batch.h[2][i], batch.h[1][i], batch.h[3][i],
          batch.h[4][i], batch.h[2][i], batch.h[4][i], batch.h[5][i];
      path[q] = PathModel(dir[q].cast<double>(),
                          Vector3d(batch.g[0][i], batch.g[1][i], batch.g[2][i]), hess, rho0[q]);
    }
    batch.size = 0;
  }

  // 1. The field where each point of the outer voxel's bricks by_outer[g0,
  // g1) starts: its density and its path's direction. Returns the voxel's
  // peak density.
  float StartFields(const OuterVoxelWork& v, uint32_t g0, uint32_t g1) {
    // Sized once for the voxel's points: resizing them brick by brick took 4 % of the time.
    size_t points = 0, q0 = 0;  // the brick's first place in rho0, dir and path
    for (uint32_t j = g0; j < g1; ++j) {
      const size_t b = uint32_t(v.by_outer[j]);
      points += v.bricks.end(b) - v.bricks.begin(b);
    }
    rho0.resize(points), dir.resize(points), path.resize(points);
    float peak = 0;
    // Points already dense enough stay where they are, and need only the
    // density, at a third of the cost of the field. A point whose neighbour
    // (the previous point of its octant, or of the last octant before it)
    // was above the target likely is too: its density comes first. Asking
    // 1.5 times the target of the neighbour took 4 % longer: more fields
    // were found dense than densities found sparse.
    bool dense_before = false;
    for (uint32_t j = g0; j < g1; ++j) {
      const size_t b = uint32_t(v.by_outer[j]);
      if (j + 1 < g1) {  // the next brick's runs and points, far apart in memory
        const size_t next = uint32_t(v.by_outer[j + 1]);
        __builtin_prefetch(&v.around[next]), __builtin_prefetch(&v.around[next].last[8]);
        const uint32_t s = v.bricks.begin(next);
        __builtin_prefetch(v.bricks.x() + s), __builtin_prefetch(v.bricks.y() + s);
        __builtin_prefetch(v.bricks.z() + s);
      }
      int64_t bx, by, bz;
      UnpackVoxelKey(v.bricks.key(b), &bx, &by, &bz);
      // The brick's points octant by octant, each from the candidates
      // within the window of some point of the octant (the box of its
      // points widened by the window): half of the brick's.
      const uint32_t s0 = v.bricks.begin(b), s1 = v.bricks.end(b);
      if (octant.size() < s1 - s0) octant.resize(s1 - s0), by_octant.resize(s1 - s0);
      const Vector3f centre =
          (Vector3f(float(bx), float(by), float(bz)) + Vector3f::Constant(0.5f)) * float(v.brick_m);
      // The octants' boxes, from empty ones: without a branch on a
      // point's being its octant's first, which mispredicted.
      constexpr float kInf = std::numeric_limits<float>::infinity();
      Vector3f lo[8], hi[8];
      std::fill(lo, lo + 8, Vector3f::Constant(kInf)), std::fill(hi, hi + 8, -lo[0]);
      uint32_t first[9] = {};  // octant oc's slots: by_octant[first[oc], first[oc + 1])
      for (uint32_t s = s0; s != s1; ++s) {
        const Vector3f p(v.bricks.x()[s], v.bricks.y()[s], v.bricks.z()[s]);
        const unsigned oc = unsigned(p.x() > centre.x()) | unsigned(p.y() > centre.y()) << 1 |
                            unsigned(p.z() > centre.z()) << 2;
        octant[s - s0] = uint8_t(oc);
        lo[oc] = lo[oc].cwiseMin(p), hi[oc] = hi[oc].cwiseMax(p);
        ++first[oc + 1];
      }
      unsigned present = 0;
      for (unsigned oc = 0; oc < 8; ++oc) present |= unsigned(first[oc + 1] > 0) << oc;
      // The slots sorted by octant (counting), in order within one: the
      // loops below then visit an octant's points without testing all.
      for (unsigned oc = 0; oc < 8; ++oc) first[oc + 1] += first[oc];
      {
        uint32_t next[8];
        std::copy(first, first + 8, next);
        for (uint32_t s = s0; s != s1; ++s) by_octant[next[octant[s - s0]]++] = s;
      }
      for (unsigned left = present; left != 0; left &= left - 1) {  // the octants present
        const unsigned oc = unsigned(std::countr_zero(left));
        const Vector3f half = Vector3f::Constant(v.kernel.half_m);
        part.Filter(v.bricks, v.weight, v.around[b], lo[oc] - half, hi[oc] + half);
        for (uint32_t at = first[oc]; at != first[oc + 1]; ++at) {
          const uint32_t s = by_octant[at];
          const Vector3f p(v.bricks.x()[s], v.bricks.y()[s], v.bricks.z()[s]);
          const size_t q = q0 + (s - s0);
          if (dense_before) {
            const double rho = DensityAt(part, p, v.kernel);
            if (rho * v.per_cm3 >= v.o.target_density_pts_cm3) {
              dir[q] = Vector3f::Zero(), rho0[q] = float(rho);
              peak = std::max(peak, rho0[q]);
              continue;
            }
          }
          const Field f = FieldAt(part, p, v.kernel);
          dense_before = f.rho * v.per_cm3 >= v.o.target_density_pts_cm3;
          rho0[q] = float(f.rho);
          peak = std::max(peak, rho0[q]);
          if (f.rho * v.per_cm3 >= v.o.target_density_pts_cm3)
            dir[q] = Vector3f::Zero();
          else if (!v.o.across_surface_only) {
            dir[q] = GradientDirection(f);
            path[q] = PathModel(dir[q].cast<double>(), f.grad, f.hess, f.rho);
          } else if (batch.Add(f, uint32_t(q)), batch.size == FieldBatch::kSize)
            FlushBatch(v.o.ridge_ratio);
        }
      }
      q0 += s1 - s0;
    }
    FlushBatch(v.o.ridge_ratio);
    return peak;
  }

  void Climb(const OuterVoxelWork& v, uint32_t g0, uint32_t g1, float peak) {
    // 2. Each point on a ridge climbs along its direction, with steps
    // inversely proportional to the normalised density, until the density
    // is high enough or stops rising. The density along the path is the
    // second-order model of its logarithm at the start: the field is
    // computed once, as the ship-mapping paper says. Across a surface blurred by Gaussian
    // noise and kernel alike the log-density is a parabola, so the model
    // peaks where the surface is.
    const double inv_peak = 1.0 / peak;
    climbers.clear();
    size_t q = 0;  // the point's place in rho0, dir and path
    for (uint32_t j = g0; j < g1; ++j) {
      const size_t b = uint32_t(v.by_outer[j]);
      for (uint32_t s = v.bricks.begin(b); s != v.bricks.end(b); ++s, ++q)
        if (!dir[q].isZero()) climbers.push_back({uint32_t(q), s});
    }
    climbed.resize(climbers.size());
    const ClimbRule rule{v.o.target_density_pts_cm3 / v.per_cm3,
                         v.o.step_scale_m,
                         v.o.max_step_m,
                         v.o.max_shift_m,
                         v.o.max_iterations,
                         inv_peak};
    (UseAvx512() ? ClimbAvx512 : ClimbSideBySide)(path.data(), rho0.data(), climbers.data(),
                                                  climbers.size(), rule, climbed.data());
    for (size_t i = 0; i < climbers.size(); ++i) {
      const double t = climbed[i];
      if (t == 0) continue;
      const auto [q, s] = climbers[i];
      const Vector3f start(v.bricks.x()[s], v.bricks.y()[s], v.bricks.z()[s]);
      const Vector3f p = start + dir[q] * float(t);
      moved.emplace_back(v.bricks.index()[s], p);
      shift_um += uint64_t(std::llround(1e6 * double((p - start).norm())));
    }
  }
};

}  // namespace

Status DenoiseOptions::Validate() const {
  const DenoiseOptions& o = *this;
  const int cells = int(std::lround(o.outer_voxel_m / o.inner_voxel_m));
  if (!(o.inner_voxel_m > 0) || cells < 4 ||
      std::abs(cells * o.inner_voxel_m - o.outer_voxel_m) > 1e-9)
    return InvalidArgument("denoise: outer_voxel_m must be a multiple (>= 4) of inner_voxel_m");
  if (o.gaussian_window < 3 || o.gaussian_window % 2 == 0 || !(o.gaussian_sigma_cells > 0))
    return InvalidArgument("denoise: gaussian_window must be odd and >= 3, sigma > 0");
  // The exponent at the window's corners stays within ExpNegative's range.
  if ((o.gaussian_window / 2 + 0.5) / o.gaussian_sigma_cells > 7)
    return InvalidArgument("denoise: gaussian_window must be at most 14 sigma wide");
  if (o.gaussian_window > cells)
    return InvalidArgument("denoise: gaussian_window must not exceed the outer voxel's cells");
  if (!(o.target_density_pts_cm3 > 0) || o.max_iterations < 1 || !(o.step_scale_m > 0) ||
      !(o.max_step_m > 0) || !(o.max_shift_m > 0))
    return InvalidArgument("denoise: positive target density, steps and iterations");
  if (!(o.ridge_ratio >= 1)) return InvalidArgument("denoise: ridge_ratio must be >= 1");
  return Status::Ok();
}

Result<DenoiseStats> DenoiseByDensityGradient(PointCloud& cloud, const DenoiseOptions& o,
                                              const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  HAZMAP_RETURN_IF_ERROR(spatial::CheckVoxelKeyRange(cloud, o.inner_voxel_m, "denoise"));
  DenoiseStats stats;
  stats.points = cloud.size();
  if (cloud.size() == 0) return stats;

  const Kernel kernel = KernelOf(o);
  // Bricks at least as wide as the window's half, a whole number to an outer
  // voxel: the 27 around a point's brick hold its window.
  const int64_t per_outer = int64_t(std::floor(o.outer_voxel_m / kernel.half_m));
  const double brick_m = o.outer_voxel_m / double(per_outer);
  const spatial::CellIndex bricks(cloud.xyz_m, brick_m);
  const HugePageVector<float> weight = WeightsInBrickOrder(cloud, bricks);
  const HugePageVector<RunsAround> around = RunsAroundBricks(bricks);
  const OuterVoxels voxels = GroupByOuterVoxel(bricks, per_outer);
  const size_t groups = voxels.size();
  stats.outer_voxels = groups;
  const OuterVoxelWork v{o,
                         kernel,
                         bricks,
                         weight.data(),
                         around.data(),
                         voxels.by_outer.data(),
                         brick_m,
                         1e-6 / std::pow(o.inner_voxel_m, 3)};

  tbb::enumerable_thread_specific<Work> works;
  std::atomic<bool> cancelled{false};
  std::atomic<size_t> done{0};
  std::mutex progress_mutex;
  tbb::parallel_for(tbb::blocked_range<size_t>(0, groups, 4), [&](const auto& range) {
    if (cancelled || interrupter.cancelled()) {
      cancelled = true;
      return;
    }
    Work& w = works.local();
    for (size_t g = range.begin(); g != range.end(); ++g) {
      const uint32_t g0 = voxels.start[g], g1 = voxels.start[g + 1];
      const float peak = w.StartFields(v, g0, g1);
      if (peak > 0) w.Climb(v, g0, g1, peak);
    }
    const size_t sofar = done += range.size();
    std::lock_guard<std::mutex> lock(progress_mutex);
    interrupter.progress(double(sofar) / double(groups), std::to_string(sofar) + " voxels");
  });
  if (cancelled) return Cancelled("denoising cancelled");  // the cloud is as it was
  uint64_t shift_um = 0;
  for (const Work& w : works) {
    for (const auto& [i, p] : w.moved) cloud.xyz_m[i] = p;
    stats.moved += w.moved.size();
    shift_um += w.shift_um;
  }
  stats.mean_shift_m = 1e-6 * double(shift_um) / double(cloud.size());
  return stats;
}

}  // namespace hazmap::reconstruction
