#include "processing/reconstruction/denoise.h"

#include "processing/core/huge_pages.h"
#include "processing/core/simd_clones.h"
#include "processing/core/voxel_key.h"
#include "processing/spatial/neighbours.h"

#include <immintrin.h>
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
namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;
using Eigen::Vector3f;

// The distance loops run over blocks of this many candidates with one
// accumulator per lane, so that they vectorise without reassociating sums.
constexpr int kLanes = 16;

// e^-a for 0 <= a < 87, to 4e-6 relative: 2^(integer) by the exponent bits
// times 2^f, |f| <= 0.5, by its Taylor series. Inline and branch-free, so the
// loops that call it vectorise (std::exp does not).
inline float ExpNegative(float a) {
  const float t = a * -1.44269504f;               // log2(e^-a)
  const int i = int(t - 0.5f);                    // round to nearest (t <= 0)
  const float x = (t - float(i)) * 0.693147181f;  // |x| <= ln(2) / 2
  const float e = 1 + x * (1 + x * (0.5f + x * (1 / 6.0f + x * (1 / 24.0f + x * (1 / 120.0f)))));
  const uint32_t bits = uint32_t(i + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return e * scale;
}

// The ship-mapping paper's density field: returns (PointCloud::count) per inner voxel,
// smoothed by a Gaussian of sigma cells truncated to a window of `window`
// cells. Accumulation keeps at most one point per 2 cm voxel, so the inner
// voxels' counts are the points' own counts; the field is summed over the
// points at their exact positions, and only where it is read: at the points,
// not on dense grids.
struct Kernel {
  float inv_2s2;  // 1 / (2 sigma^2), m^-2
  float half_m;   // the window's half width: points beyond it do not count
  // m^-1: offsets times this square to the exponent in powers of 2,
  // sqrt(log2(e) / (2 sigma^2)).
  float log2_scale;
  double inv_s2;  // 1 / sigma^2
  double norm;    // reads returns per inner voxel: 1 / (sum of the discrete kernel)^3
};

// The slots of the bricks around a brick (27 with it): a run per row of
// three.
struct RunsAround {
  uint32_t first[9], last[9];
  int count = 0;
};

// The points of the bricks' slots in the runs `around` (coordinates from
// `bricks`, weights from w) that lie in the box [lo, hi], copied to ox, oy,
// oz, ow (room for the runs' points and a lane block more each), in order;
// returns how many. Read in place: copying the 27 bricks' points first, to
// filter them a block at a time, took nearly as long as the filters (10.7
// against 12.5 ms, instrumented).
using BoxFilter = size_t (*)(const spatial::CellIndex& bricks, const float* w,
                             const RunsAround& around, const Vector3f& lo, const Vector3f& hi,
                             float* ox, float* oy, float* oz, float* ow);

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

// The same with AVX-512's compress, which writes a block's kept points in one
// instruction per array: the scalar copy cost more than the candidates it
// spared the sums. The last block of a run reads past it (the index's arrays
// and w are padded), its lanes there masked off.
HAZMAP_AVX512 size_t FilterInBoxAvx512(const spatial::CellIndex& bricks, const float* w,
                                       const RunsAround& around, const Vector3f& lo,
                                       const Vector3f& hi, float* ox, float* oy, float* oz,
                                       float* ow) {
  static_assert(spatial::CellIndex::kRunPadding >= kLanes);
  const __m512 lx = _mm512_set1_ps(lo.x()), ly = _mm512_set1_ps(lo.y()),
               lz = _mm512_set1_ps(lo.z()), hx = _mm512_set1_ps(hi.x()),
               hy = _mm512_set1_ps(hi.y()), hz = _mm512_set1_ps(hi.z());
  size_t n = 0;
  for (int r = 0; r < around.count; ++r) {
    const uint32_t first = around.first[r], len = around.last[r] - first;
    for (uint32_t j = 0; j < len; j += kLanes) {
      const size_t s = first + j;
      const __m512 vx = _mm512_loadu_ps(bricks.x() + s), vy = _mm512_loadu_ps(bricks.y() + s),
                   vz = _mm512_loadu_ps(bricks.z() + s);
      __mmask16 in = len - j >= kLanes ? __mmask16(0xFFFF) : __mmask16((1u << (len - j)) - 1);
      in = _mm512_mask_cmp_ps_mask(in, vx, lx, _CMP_GE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vx, hx, _CMP_LE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vy, ly, _CMP_GE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vy, hy, _CMP_LE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vz, lz, _CMP_GE_OQ);
      in = _mm512_mask_cmp_ps_mask(in, vz, hz, _CMP_LE_OQ);
      // n at most the points read so far: the 16 written stay within the room.
      _mm512_storeu_ps(ox + n, _mm512_maskz_compress_ps(in, vx));
      _mm512_storeu_ps(oy + n, _mm512_maskz_compress_ps(in, vy));
      _mm512_storeu_ps(oz + n, _mm512_maskz_compress_ps(in, vz));
      _mm512_storeu_ps(ow + n, _mm512_maskz_compress_ps(in, _mm512_loadu_ps(w + s)));
      n += size_t(_mm_popcnt_u32(in));
    }
  }
  return n;
}

// The candidates of a part of the bricks around one, padded with weightless
// points far away to a whole number of lane blocks.
struct Near {
  std::vector<float> x, y, z, w;  // the first `size` hold the points
  size_t size = 0;

  // The points of the bricks around one (its runs `around`, their weights
  // w) within the box [box_lo, box_hi], and a little more so that rounding
  // loses none. A window far from the faces of the 27 bricks' box holds far
  // fewer points than they do.
  void Filter(const spatial::CellIndex& bricks, const float* weight, const RunsAround& around,
              const Vector3f& box_lo, const Vector3f& box_hi) {
    const BoxFilter filter = UseAvx512() ? FilterInBoxAvx512 : FilterInBox;
    size_t m = 0;
    for (int r = 0; r < around.count; ++r) m += around.last[r] - around.first[r];
    if (x.size() < m + kLanes)
      x.resize(m + kLanes), y.resize(m + kLanes), z.resize(m + kLanes), w.resize(m + kLanes);
    const Vector3f slack = Vector3f::Constant(1e-4f);
    size = filter(bricks, weight, around, box_lo - slack, box_hi + slack, x.data(), y.data(),
                  z.data(), w.data());
    const Vector3f pad = box_lo - Vector3f::Constant(10.0f);  // outside every window read here
    // A whole block, of which the first few are kept: an array at a time, a
    // vector store each.
    std::fill_n(x.data() + size, kLanes, pad.x()), std::fill_n(y.data() + size, kLanes, pad.y());
    std::fill_n(z.data() + size, kLanes, pad.z()), std::fill_n(w.data() + size, kLanes, 0.0f);
    size = (size + kLanes - 1) / kLanes * kLanes;
  }
};

// 1 where the offset lies in the window, else 0. A float, not a bool: a
// select would be a branch to the vectoriser.
inline float InWindow(float dx, float dy, float dz, float half) {
  return float(std::max(std::max(std::abs(dx), std::abs(dy)), std::abs(dz)) <= half);
}

// The field at p: value, gradient and Hessian, in returns per inner voxel
// (and per m, per m^2).
struct Field {
  double rho;
  Vector3d grad;
  Matrix3d hess;
};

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

HAZMAP_AVX512_BEGIN
// The same sums in AVX-512 instructions the vectoriser does not choose, in
// 30 where it took 47 a block: the window test by the largest of the offsets'
// magnitudes (vrangeps), 2^x by vscalefps, the offsets scaled so that their
// squared length is the exponent of 2. Totals in float, by halving.
template <bool kDerivatives>
HAZMAP_AVX512 void TotalsOverWindowAvx512(const Near& n, const Vector3f& p, const Kernel& k,
                                          double (&t)[10]) {
  constexpr int kSums = kDerivatives ? 10 : 1;
  constexpr int kMaxAbsNoSign = 0x0B;  // vrangeps: the larger magnitude, its sign cleared
  // 2^f for |f| <= 1/2 to 3.5e-6 relative: interpolation at Chebyshev nodes.
  const __m512 c1 = _mm512_set1_ps(0.693121045f), c2 = _mm512_set1_ps(0.240223490f),
               c3 = _mm512_set1_ps(0.0559219758f), c4 = _mm512_set1_ps(0.00966636852f),
               one = _mm512_set1_ps(1.0f);
  const __m512 scale = _mm512_set1_ps(k.log2_scale), half = _mm512_set1_ps(k.half_m * k.log2_scale);
  const __m512 px = _mm512_set1_ps(p.x() * k.log2_scale), py = _mm512_set1_ps(p.y() * k.log2_scale),
               pz = _mm512_set1_ps(p.z() * k.log2_scale);
  // The sums start from the first block's terms: zeroing them beforehand
  // was a string store, 5 % of this function's time.
  __m512 acc[10];
  auto block = [&](size_t j, auto first) HAZMAP_AVX512 {
    const __m512 dx = _mm512_fmsub_ps(_mm512_loadu_ps(n.x.data() + j), scale, px),
                 dy = _mm512_fmsub_ps(_mm512_loadu_ps(n.y.data() + j), scale, py),
                 dz = _mm512_fmsub_ps(_mm512_loadu_ps(n.z.data() + j), scale, pz);
    const __mmask16 in = _mm512_cmp_ps_mask(
        _mm512_range_ps(_mm512_range_ps(dx, dy, kMaxAbsNoSign), dz, kMaxAbsNoSign), half,
        _CMP_LE_OQ);
    // x = -|d|^2 = whole + f; e = w 2^f 2^whole, 0 where it underflows.
    __m512 x = _mm512_fnmsub_ps(dy, dy, _mm512_mul_ps(dx, dx));
    x = _mm512_fnmadd_ps(dz, dz, x);
    const __m512 whole =
        _mm512_mask_roundscale_ps(x, 0xFFFF, x, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    const __m512 f = _mm512_sub_ps(x, whole);
    __m512 e = _mm512_fmadd_ps(c4, f, c3);
    e = _mm512_fmadd_ps(e, f, c2);
    e = _mm512_fmadd_ps(e, f, c1);
    e = _mm512_fmadd_ps(e, f, one);
    e = _mm512_maskz_mul_ps(in, _mm512_mask_scalef_ps(e, 0xFFFF, e, whole),
                            _mm512_loadu_ps(n.w.data() + j));
    auto add = [&](int i, __m512 v) HAZMAP_AVX512 {
      if constexpr (decltype(first)::value)
        acc[i] = v;
      else
        acc[i] = _mm512_add_ps(acc[i], v);
    };
    auto add_product = [&](int i, __m512 a, __m512 b) HAZMAP_AVX512 {
      if constexpr (decltype(first)::value)
        acc[i] = _mm512_mul_ps(a, b);
      else
        acc[i] = _mm512_fmadd_ps(a, b, acc[i]);
    };
    add(0, e);
    if constexpr (kDerivatives) {
      const __m512 ex = _mm512_mul_ps(e, dx), ey = _mm512_mul_ps(e, dy), ez = _mm512_mul_ps(e, dz);
      add(1, ex), add(2, ey), add(3, ez);
      add_product(4, ex, dx), add_product(5, ex, dy), add_product(6, ex, dz);
      add_product(7, ey, dy), add_product(8, ey, dz), add_product(9, ez, dz);
    }
  };
  if (n.size == 0) {
    std::fill(t, t + kSums, 0.0);
    return;
  }
  block(0, std::true_type{});
  for (size_t j = kLanes; j < n.size; j += kLanes) block(j, std::false_type{});
  // Back to metres: the first moments divided by the scale, the second by its square.
  const double inv = 1.0 / double(k.log2_scale),
               unscale[10] = {1,         inv,       inv,       inv,       inv * inv,
                              inv * inv, inv * inv, inv * inv, inv * inv, inv * inv};
  if constexpr (!kDerivatives) {
    // The density's total by the same halving as below, to the same float:
    // a point's density does not depend on whether its field was summed.
    const __m512 a = acc[0];
    __m128 v = _mm_add_ps(_mm_add_ps(_mm512_extractf32x4_ps(a, 0), _mm512_extractf32x4_ps(a, 2)),
                          _mm_add_ps(_mm512_extractf32x4_ps(a, 1), _mm512_extractf32x4_ps(a, 3)));
    v = _mm_add_ps(v, _mm_permute_ps(v, 0x4E));
    v = _mm_add_ps(v, _mm_permute_ps(v, 0xB1));
    t[0] = double(_mm_cvtss_f32(v));
    return;
  }
  // Ten lane totals by halving: pairs of sums side by side in 8 lanes each,
  // then fours in 4 lanes each, then within each group of 4.
  __m512 pairs[5];
  for (int a = 0; a < 5; ++a) {
    const __m512 u = acc[2 * a], v = acc[2 * a + 1];
    pairs[a] = _mm512_add_ps(_mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0x44),
                             _mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0xEE));
  }
  const __m512 zero = _mm512_setzero_ps();
  __m512 fours[3];
  for (int a = 0; a < 3; ++a) {
    const __m512 u = pairs[2 * a], v = a < 2 ? pairs[2 * a + 1] : zero;
    fours[a] = _mm512_add_ps(_mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0x88),
                             _mm512_mask_shuffle_f32x4(u, 0xFFFF, u, v, 0xDD));
  }
  alignas(64) float out[3][kLanes];
  for (int a = 0; a < 3; ++a) {
    __m512 v = fours[a];
    v = _mm512_add_ps(v, _mm512_permute_ps(v, 0x4E));  // lanes (2, 3, 0, 1) of each four
    v = _mm512_add_ps(v, _mm512_permute_ps(v, 0xB1));  // (1, 0, 3, 2)
    _mm512_store_ps(out[a], v);
  }
  // Quarter q of fours[a] holds sum 4a + q.
  for (int i = 0; i < 10; ++i) t[i] = double(out[i / 4][4 * (i % 4)]) * unscale[i];
}

HAZMAP_AVX512_END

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

// The fields at points whose paths' directions are still to be found, a
// batch at a time: the test below runs on all of a batch at once, in vector
// lanes, where one at a time it spent its time waiting on its divisions.
struct FieldBatch {
  static constexpr int kSize = 16;  // two AVX-512 vectors of doubles
  double h[6][kSize] = {};          // the Hessian: xx, xy, xz, yy, yz, zz
  double g[3][kSize] = {};          // the gradient
  uint32_t q[kSize] = {};           // the points' places in Work::dir
  int size = 0;

  void Add(const Field& f, uint32_t at) {
    const Matrix3d& m = f.hess;
    const double v[6] = {m(0, 0), m(0, 1), m(0, 2), m(1, 1), m(1, 2), m(2, 2)};
    for (int i = 0; i < 6; ++i) h[i][size] = v[i];
    for (int i = 0; i < 3; ++i) g[i][size] = f.grad[i];
    q[size++] = at;
  }
};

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

HAZMAP_AVX512_BEGIN
HAZMAP_AVX512 inline __mmask8 Less(__m512d u, __m512d v) {
  return _mm512_cmp_pd_mask(u, v, _CMP_LT_OQ);
}
HAZMAP_AVX512 inline void Cross(const __m512d* u, const __m512d* v, __m512d* w) {
  w[0] = u[1] * v[2] - u[2] * v[1], w[1] = u[2] * v[0] - u[0] * v[2];
  w[2] = u[0] * v[1] - u[1] * v[0];
}
HAZMAP_AVX512 inline __m512d Norm2(const __m512d* w) {
  return w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
}

// The same in AVX-512 intrinsics, the batch's points 8 to a vector: the
// vectoriser left the function above scalar. The two vectors' Newton steps
// interleave, each waiting on its division while the other's runs.
HAZMAP_AVX512 void RidgeDirectionsAvx512(const FieldBatch& in, double ratio,
                                         float (&dir)[3][FieldBatch::kSize]) {
  constexpr int H = FieldBatch::kSize / 8;
  static_assert(H * 8 == FieldBatch::kSize);
  const __m512d zero = _mm512_setzero_pd();
  __m512d a[H], d[H], f[H], b[H], e[H], c[H], c2[H], c1[H], c0[H], scale[H], l[H];
  __mmask8 valid[H], active[H];
  for (int h = 0; h < H; ++h) {
    a[h] = _mm512_loadu_pd(in.h[0] + 8 * h), d[h] = _mm512_loadu_pd(in.h[1] + 8 * h);
    f[h] = _mm512_loadu_pd(in.h[2] + 8 * h), b[h] = _mm512_loadu_pd(in.h[3] + 8 * h);
    e[h] = _mm512_loadu_pd(in.h[4] + 8 * h), c[h] = _mm512_loadu_pd(in.h[5] + 8 * h);
    c2[h] = a[h] + b[h] + c[h];
    c1[h] = a[h] * b[h] + a[h] * c[h] + b[h] * c[h] - d[h] * d[h] - e[h] * e[h] - f[h] * f[h];
    c0[h] = a[h] * (b[h] * c[h] - e[h] * e[h]) - d[h] * (d[h] * c[h] - e[h] * f[h]) +
            f[h] * (d[h] * e[h] - b[h] * f[h]);
    scale[h] = _mm512_abs_pd(a[h]) + _mm512_abs_pd(b[h]) + _mm512_abs_pd(c[h]) +
               _mm512_abs_pd(d[h]) + _mm512_abs_pd(e[h]) + _mm512_abs_pd(f[h]);
    const __m512d m = c2[h] / 3;
    const __m512d spread = (a[h] - m) * (a[h] - m) + (b[h] - m) * (b[h] - m) +
                           (c[h] - m) * (c[h] - m) + 2 * (d[h] * d[h] + e[h] * e[h] + f[h] * f[h]);
    l[h] = m - _mm512_sqrt_pd(2.0 / 3.0 * spread);
    const int lanes = std::clamp(in.size - 8 * h, 0, 8);
    valid[h] = __mmask8((1u << lanes) - 1) & Less(zero, scale[h]) &
               _mm512_cmp_pd_mask(scale[h], _mm512_set1_pd(1e300), _CMP_LE_OQ);
    active[h] = valid[h];
  }
  for (int it = 0; it < 64; ++it) {
    unsigned any = 0;
    for (int h = 0; h < H; ++h) {
      const __m512d p = ((l[h] - c2[h]) * l[h] + c1[h]) * l[h] - c0[h],
                    dp = (3 * l[h] - 2 * c2[h]) * l[h] + c1[h];
      const __mmask8 go = active[h] & Less(p, zero) & Less(zero, dp);
      const __m512d step = _mm512_maskz_div_pd(go, p, dp);
      l[h] = l[h] - step;
      active[h] = go & Less(1e-13 * scale[h], -step);
      any |= active[h];
    }
    if (!any) break;
  }
  for (int h = 0; h < H; ++h) {
    const __m512d beta = l[h] - c2[h], gamma = c1[h] + l[h] * beta;
    const __m512d l1 = 0.5 * (-beta - _mm512_sqrt_pd(_mm512_max_pd(zero, beta * beta - 4 * gamma)));
    const __mmask8 ridge = valid[h] & Less(l[h], zero) & Less(ratio * _mm512_abs_pd(l1), -l[h]);
    const __m512d r0[3] = {a[h] - l[h], d[h], f[h]}, r1[3] = {d[h], b[h] - l[h], e[h]},
                  r2[3] = {f[h], e[h], c[h] - l[h]};
    __m512d x01[3], x02[3], x12[3];
    Cross(r0, r1, x01), Cross(r0, r2, x02), Cross(r1, r2, x12);
    const __m512d n01 = Norm2(x01), n02 = Norm2(x02), n12 = Norm2(x12);
    const __mmask8 use02 = Less(n01, n02), use12 = Less(_mm512_max_pd(n01, n02), n12);
    __m512d n[3];
    for (int k = 0; k < 3; ++k)
      n[k] = _mm512_mask_blend_pd(use12, _mm512_mask_blend_pd(use02, x01[k], x02[k]), x12[k]);
    const __m512d best = _mm512_mask_blend_pd(use12, _mm512_mask_blend_pd(use02, n01, n02), n12);
    const __mmask8 positive = Less(zero, best);
    const __m512d along =
        (n[0] * _mm512_loadu_pd(in.g[0] + 8 * h) + n[1] * _mm512_loadu_pd(in.g[1] + 8 * h) +
         n[2] * _mm512_loadu_pd(in.g[2] + 8 * h)) /
        _mm512_mask_blend_pd(positive, _mm512_set1_pd(1), best);
    __m512d v[3];
    for (int k = 0; k < 3; ++k) v[k] = n[k] * along;
    const __m512d length = _mm512_sqrt_pd(Norm2(v));
    const __mmask8 move = ridge & positive & Less(_mm512_set1_pd(1e-12), length);
    for (int k = 0; k < 3; ++k)
      _mm256_storeu_ps(dir[k] + 8 * h, _mm512_cvtpd_ps(_mm512_maskz_div_pd(move, v[k], length)));
  }
}

HAZMAP_AVX512_END

// The plain gradient's direction, without the test above.
Vector3f GradientDirection(const Field& f) {
  const double norm = f.grad.norm();
  return norm > 1e-12 ? Vector3f((f.grad / norm).cast<float>()) : Vector3f::Zero();
}

// The log-density along a unit direction d from where the field f was
// taken, to second order: log rho(p + t d) = log rho + slope t + curv t^2 / 2.
struct PathModel {
  double slope = 0, curv = 0;  // m^-1, m^-2

  PathModel() = default;
  PathModel(const Vector3d& d, const Vector3d& grad, const Matrix3d& hess, double rho)
      : slope(d.dot(grad) / rho), curv(d.dot(hess * d) / rho - slope * slope) {}
  double DensityAt(double rho0, double t) const {
    return rho0 * std::exp(t * (slope + 0.5 * curv * t));
  }
};

// How the paths climb, as DenoiseOptions says; densities in returns per inner
// voxel.
struct ClimbRule {
  double target_rho;
  double step_scale_m, max_step_m, max_shift_m;
  int max_steps;
  double inv_peak;  // 1 / the outer voxel's peak density
};

// How far each path climbs: t[i] for the path of climber i = (q, slot),
// path[q] its model, rho0[q] its density at the start. The paths advance a
// step at a time, kSideBySide of them in turn: a path's steps wait on each
// other's exponential and division, different paths' do not. Alone, a path
// spent most of its time waiting.
using Climber = std::pair<uint32_t, uint32_t>;
using PathClimb = void (*)(const PathModel* path, const float* rho0, const Climber* climbers,
                           size_t n, const ClimbRule& rule, double* t);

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

HAZMAP_AVX512_BEGIN
// e^x (x >= -700) to 3e-13 relative: x = k ln 2 + r, |r| <=
// ln 2 / 2, e^r by its Taylor series to r^10.
HAZMAP_AVX512 inline __m512d ExpAvx512(__m512d x) {
  const __m512d k = _mm512_roundscale_pd(_mm512_mul_pd(x, _mm512_set1_pd(1.4426950408889634)),
                                         _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512d r = _mm512_fnmadd_pd(k, _mm512_set1_pd(0.693147180369123816490), x);
  r = _mm512_fnmadd_pd(k, _mm512_set1_pd(1.90821492927058770002e-10), r);
  __m512d e = _mm512_set1_pd(1.0 / 3628800);
  constexpr double kInverseFactorials[10] = {1.0 / 362880, 1.0 / 40320, 1.0 / 5040, 1.0 / 720,
                                             1.0 / 120,    1.0 / 24,    1.0 / 6,    0.5,
                                             1.0,          1.0};
  for (double c : kInverseFactorials) e = _mm512_fmadd_pd(e, r, _mm512_set1_pd(c));
  return _mm512_scalef_pd(e, k);
}

// The same, 8 paths in the lanes of a vector, in log-density: whether the
// density still rises is whether its exponent does; the exponential gives
// the density for the step and the target.
HAZMAP_AVX512 void ClimbAvx512(const PathModel* path, const float* rho0, const Climber* climbers,
                               size_t n, const ClimbRule& rule, double* t_out) {
  const __m512d target = _mm512_set1_pd(rule.target_rho), inv_peak = _mm512_set1_pd(rule.inv_peak),
                scale = _mm512_set1_pd(rule.step_scale_m),
                max_step = _mm512_set1_pd(rule.max_step_m),
                max_shift = _mm512_set1_pd(rule.max_shift_m), floor = _mm512_set1_pd(1e-3);
  for (size_t i0 = 0; i0 < n; i0 += 8) {
    const int lanes = int(std::min<size_t>(8, n - i0));
    alignas(64) double slope[8] = {}, half_curv[8] = {}, start[8] = {};
    for (int l = 0; l < lanes; ++l) {
      const uint32_t q = climbers[i0 + l].first;
      slope[l] = path[q].slope, half_curv[l] = 0.5 * path[q].curv, start[l] = rho0[q];
    }
    const __m512d vs = _mm512_load_pd(slope), vc = _mm512_load_pd(half_curv),
                  r0 = _mm512_load_pd(start);
    __m512d t = _mm512_setzero_pd(), x = _mm512_setzero_pd();  // x: log(rho / rho0)
    __mmask8 active = __mmask8((1u << lanes) - 1);
    for (int it = 0; it < rule.max_steps && active; ++it) {
      const __m512d rho = _mm512_mul_pd(r0, ExpAvx512(x));
      active = _mm512_mask_cmp_pd_mask(active, rho, target, _CMP_LT_OQ);
      const __m512d step = _mm512_min_pd(
          max_step, _mm512_div_pd(scale, _mm512_max_pd(_mm512_mul_pd(rho, inv_peak), floor)));
      const __m512d next = _mm512_add_pd(t, step);
      active = _mm512_mask_cmp_pd_mask(active, next, max_shift, _CMP_LE_OQ);
      const __m512d x_next = _mm512_mul_pd(next, _mm512_fmadd_pd(vc, next, vs));
      active = _mm512_mask_cmp_pd_mask(active, x_next, x, _CMP_GT_OQ);  // else past the ridge
      t = _mm512_mask_mov_pd(t, active, next), x = _mm512_mask_mov_pd(x, active, x_next);
    }
    alignas(64) double out[8];
    _mm512_store_pd(out, t);
    std::copy(out, out + lanes, t_out + i0);
  }
}
HAZMAP_AVX512_END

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

Status OutlierOptions::Validate() const {
  if (k < 1 || k > 256 || !(std_ratio > 0) || !(search_radius_m > 0) || statistics_step < 1)
    return InvalidArgument(
        "outliers: k in [1, 256], std_ratio > 0, search_radius_m > 0, statistics_step >= 1");
  return Status::Ok();
}

Result<DenoiseStats> DenoiseByDensityGradient(PointCloud& cloud, const DenoiseOptions& o,
                                              const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  const int halo = o.gaussian_window / 2;
  HAZMAP_RETURN_IF_ERROR(spatial::CheckVoxelKeyRange(cloud, o.inner_voxel_m, "denoise"));
  DenoiseStats stats;
  stats.points = cloud.size();
  if (cloud.size() == 0) return stats;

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
  // Bricks at least as wide as the window's half, a whole number to an outer
  // voxel: the 27 around a point's brick hold its window.
  const int64_t per_outer = int64_t(std::floor(o.outer_voxel_m / kernel.half_m));
  const double brick_m = o.outer_voxel_m / double(per_outer);
  const spatial::CellIndex bricks(cloud.xyz_m, brick_m);
  const size_t n = cloud.size(), nb = bricks.cells();
  // The returns each point stands for, in the bricks' order.
  HugePageVector<float> weight(n + spatial::CellIndex::kRunPadding, 1.0f);
  if (!cloud.count.empty())
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 14), [&](const auto& r) {
      for (size_t s = r.begin(); s != r.end(); ++s)
        weight[s] = float(cloud.count[bricks.index()[s]]);
    });

  // The runs around every brick, by sweeps through the bricks in key order.
  // Sweeping each outer voxel's bricks apart restarted the cursors with
  // every voxel and moved them far at every row of its bricks: 8 % of the
  // denoiser's time.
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

  // Bricks grouped by outer voxel, the unit of work and of normalisation:
  // each brick's voxel numbered densely in their box, above the brick, and
  // sorted by it (a radix sort; sorting pairs of keys and bricks took 2 % of
  // the denoiser's time).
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
  HugePageVector<uint64_t> by_outer(nb);  // (voxel number) << 32 | brick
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
  std::vector<uint32_t> group_start;
  for (size_t g = 0; g < nb; ++g)
    if (g == 0 || by_outer[g] >> 32 != by_outer[g - 1] >> 32) group_start.push_back(uint32_t(g));
  group_start.push_back(uint32_t(nb));
  const size_t groups = group_start.size() - 1;
  stats.outer_voxels = groups;

  // Per thread: the gathers around a brick and the field where the points of
  // an outer voxel start.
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
  };
  tbb::enumerable_thread_specific<Work> works;
  const double per_cm3 =
      1e-6 / std::pow(o.inner_voxel_m, 3);  // returns per inner voxel -> per cm^3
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
      const uint32_t g0 = group_start[g], g1 = group_start[g + 1];
      // 1. The field where each point starts: its density and its path's
      // direction; the outer voxel's peak density.
      // Sized once for the voxel's points: resizing them brick by brick took 4 % of the time.
      size_t points = 0, q0 = 0;  // the brick's first place in rho0, dir and path
      for (uint32_t j = g0; j < g1; ++j) {
        const size_t b = uint32_t(by_outer[j]);
        points += bricks.end(b) - bricks.begin(b);
      }
      w.rho0.resize(points), w.dir.resize(points), w.path.resize(points);
      float peak = 0;
      // Points already dense enough stay where they are, and need only the
      // density, at a third of the cost of the field. A point whose neighbour
      // (the previous point of its octant, or of the last octant before it)
      // was above the target likely is too: its density comes first. Asking
      // 1.5 times the target of the neighbour took 4 % longer: more fields
      // were found dense than densities found sparse.
      bool dense_before = false;
      for (uint32_t j = g0; j < g1; ++j) {
        const size_t b = uint32_t(by_outer[j]);
        if (j + 1 < g1) {  // the next brick's runs and points, far apart in memory
          const size_t next = uint32_t(by_outer[j + 1]);
          __builtin_prefetch(&around[next]), __builtin_prefetch(&around[next].last[8]);
          const uint32_t s = bricks.begin(next);
          __builtin_prefetch(bricks.x() + s), __builtin_prefetch(bricks.y() + s);
          __builtin_prefetch(bricks.z() + s);
        }
        int64_t bx, by, bz;
        UnpackVoxelKey(bricks.key(b), &bx, &by, &bz);
        // The brick's points octant by octant, each from the candidates
        // within the window of some point of the octant (the box of its
        // points widened by the window): half of the brick's.
        const uint32_t s0 = bricks.begin(b), s1 = bricks.end(b);
        if (w.octant.size() < s1 - s0) w.octant.resize(s1 - s0), w.by_octant.resize(s1 - s0);
        const Vector3f centre =
            (Vector3f(float(bx), float(by), float(bz)) + Vector3f::Constant(0.5f)) * float(brick_m);
        // The octants' boxes, from empty ones: without a branch on a
        // point's being its octant's first, which mispredicted.
        constexpr float kInf = std::numeric_limits<float>::infinity();
        Vector3f lo[8], hi[8];
        std::fill(lo, lo + 8, Vector3f::Constant(kInf)), std::fill(hi, hi + 8, -lo[0]);
        uint32_t first[9] = {};  // octant oc's slots: by_octant[first[oc], first[oc + 1])
        for (uint32_t s = s0; s != s1; ++s) {
          const Vector3f p(bricks.x()[s], bricks.y()[s], bricks.z()[s]);
          const unsigned oc = unsigned(p.x() > centre.x()) | unsigned(p.y() > centre.y()) << 1 |
                              unsigned(p.z() > centre.z()) << 2;
          w.octant[s - s0] = uint8_t(oc);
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
          for (uint32_t s = s0; s != s1; ++s) w.by_octant[next[w.octant[s - s0]]++] = s;
        }
        for (unsigned left = present; left != 0; left &= left - 1) {  // the octants present
          const unsigned oc = unsigned(std::countr_zero(left));
          const Vector3f half = Vector3f::Constant(kernel.half_m);
          w.part.Filter(bricks, weight.data(), around[b], lo[oc] - half, hi[oc] + half);
          for (uint32_t at = first[oc]; at != first[oc + 1]; ++at) {
            const uint32_t s = w.by_octant[at];
            const Vector3f p(bricks.x()[s], bricks.y()[s], bricks.z()[s]);
            const size_t q = q0 + (s - s0);
            if (dense_before) {
              const double rho = DensityAt(w.part, p, kernel);
              if (rho * per_cm3 >= o.target_density_pts_cm3) {
                w.dir[q] = Vector3f::Zero(), w.rho0[q] = float(rho);
                peak = std::max(peak, w.rho0[q]);
                continue;
              }
            }
            const Field f = FieldAt(w.part, p, kernel);
            dense_before = f.rho * per_cm3 >= o.target_density_pts_cm3;
            w.rho0[q] = float(f.rho);
            peak = std::max(peak, w.rho0[q]);
            if (f.rho * per_cm3 >= o.target_density_pts_cm3)
              w.dir[q] = Vector3f::Zero();
            else if (!o.across_surface_only) {
              w.dir[q] = GradientDirection(f);
              w.path[q] = PathModel(w.dir[q].cast<double>(), f.grad, f.hess, f.rho);
            } else if (w.batch.Add(f, uint32_t(q)), w.batch.size == FieldBatch::kSize)
              w.FlushBatch(o.ridge_ratio);
          }
        }
        q0 += s1 - s0;
      }
      w.FlushBatch(o.ridge_ratio);
      if (!(peak > 0)) continue;
      // 2. Each point on a ridge climbs along its direction, with steps
      // inversely proportional to the normalised density, until the density
      // is high enough or stops rising. The density along the path is the
      // second-order model of its logarithm at the start: the field is
      // computed once, as the ship-mapping paper says. Across a surface blurred by Gaussian
      // noise and kernel alike the log-density is a parabola, so the model
      // peaks where the surface is.
      const double inv_peak = 1.0 / peak;
      w.climbers.clear();
      size_t q = 0;  // the point's place in rho0, dir and path
      for (uint32_t j = g0; j < g1; ++j) {
        const size_t b = uint32_t(by_outer[j]);
        for (uint32_t s = bricks.begin(b); s != bricks.end(b); ++s, ++q)
          if (!w.dir[q].isZero()) w.climbers.push_back({uint32_t(q), s});
      }
      w.climbed.resize(w.climbers.size());
      const ClimbRule rule{o.target_density_pts_cm3 / per_cm3,
                           o.step_scale_m,
                           o.max_step_m,
                           o.max_shift_m,
                           o.max_iterations,
                           inv_peak};
      (UseAvx512() ? ClimbAvx512 : ClimbSideBySide)(w.path.data(), w.rho0.data(), w.climbers.data(),
                                                    w.climbers.size(), rule, w.climbed.data());
      for (size_t i = 0; i < w.climbers.size(); ++i) {
        const double t = w.climbed[i];
        if (t == 0) continue;
        const auto [q, s] = w.climbers[i];
        const Vector3f start(bricks.x()[s], bricks.y()[s], bricks.z()[s]);
        const Vector3f p = start + w.dir[q] * float(t);
        w.moved.emplace_back(bricks.index()[s], p);
        w.shift_um += uint64_t(std::llround(1e6 * double((p - start).norm())));
      }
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
  stats.mean_shift_m = 1e-6 * double(shift_um) / double(n);
  return stats;
}

Result<OutlierStats> RemoveStatisticalOutliers(PointCloud& cloud, const OutlierOptions& o,
                                               const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  OutlierStats stats;
  stats.points = cloud.size();
  if (cloud.size() < 2) return stats;
  // The threshold from the mean distances (to the k nearest, the missing
  // ones counted at the radius) of every statistics_step-th point, then the
  // points beyond it.
  const size_t step = size_t(o.statistics_step);
  HAZMAP_ASSIGN_OR_RETURN(spatial::KNearestSearch search,
                          spatial::KNearestSearch::Build(cloud, {o.k, o.search_radius_m}));
  HugePageVector<float> mean_dist((cloud.size() + step - 1) / step);
  HAZMAP_RETURN_IF_ERROR(search.MeanDistances(interrupter, mean_dist, step));
  double sum = 0, sum2 = 0;
  for (float m : mean_dist) sum += m, sum2 += double(m) * m;
  const double mean = sum / double(mean_dist.size());
  const double sd = std::sqrt(std::max(0.0, sum2 / double(mean_dist.size()) - mean * mean));
  stats.threshold_m = mean + o.std_ratio * sd;
  stats.sampled = mean_dist.size();
  HugePageVector<uint8_t> beyond(cloud.size());
  if (step == 1)  // every point's mean is known
    for (size_t i = 0; i < cloud.size(); ++i) beyond[i] = mean_dist[i] > stats.threshold_m;
  else
    HAZMAP_RETURN_IF_ERROR(search.MarkMeanBeyond(float(stats.threshold_m), interrupter, beyond));
  // Kept points move down in place, with every attribute the cloud has (no
  // second cloud to allocate), the chunks in parallel: a chunk's points move
  // down within it, but the first few, bound for the chunk before (which may
  // still be reading them), wait in a stash: as many as were removed before
  // the chunk. One chunk after another took 1.7 ms of the bench cloud's
  // outlier removal.
  const size_t n = cloud.size();
  constexpr size_t kChunks = 16;
  auto chunk_begin = [&](size_t c) { return c * n / kChunks; };
  std::array<size_t, kChunks + 1> kept_before{};  // [c]: where chunk c's kept points go
  tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
    for (size_t i = chunk_begin(c); i != chunk_begin(c + 1); ++i) kept_before[c + 1] += !beyond[i];
  });
  for (size_t c = 0; c < kChunks; ++c) kept_before[c + 1] += kept_before[c];
  auto compact = [&](auto& attribute) {
    if (attribute.size() != n) return;
    std::array<std::vector<typename std::decay_t<decltype(attribute)>::value_type>, kChunks> stash;
    tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
      const size_t begin = chunk_begin(c), end = chunk_begin(c + 1);
      size_t i = begin, w = kept_before[c];
      for (; i != end && w < begin; ++i)
        if (!beyond[i]) stash[c].push_back(attribute[i]), ++w;
      for (; i != end; ++i) attribute[w] = attribute[i], w += !beyond[i];  // w <= i
    });
    tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
      std::copy(stash[c].begin(), stash[c].end(), attribute.begin() + ptrdiff_t(kept_before[c]));
    });
    attribute.resize(kept_before[kChunks]);
  };
  compact(cloud.intensity), compact(cloud.t_s), compact(cloud.count), compact(cloud.normal);
  compact(cloud.rgb), compact(cloud.label), compact(cloud.label_confidence);
  compact(cloud.xyz_m);
  stats.removed = n - cloud.size();
  interrupter.progress(1.0, std::to_string(stats.removed) + " outliers removed");
  return stats;
}

}  // namespace hazmap::reconstruction
