#include "processing/spatial/k_nearest.h"

#include <immintrin.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <utility>

#include "processing/core/simd_clones.h"
#include "processing/core/voxel_key.h"

namespace hazmap::spatial {
namespace {

using Eigen::Vector3f;

constexpr double kMinCell = 0.01;  // m: the finest search cell

// The selection loops run over blocks of this many candidates, one
// accumulator per lane, so that they vectorise without reassociating sums.
constexpr size_t kLanes = 16;
static_assert(CellIndex::kRunPadding >= kLanes);

// The candidates around a cell: runs of the grid's slots, read in place.
struct Candidates {
  struct Run {
    uint32_t first, last;
  };
  Run runs[25];
  int count = 0;
  size_t size = 0;

  // The points of the 27 cells around cell (cx, cy, cz) of `grid`.
  void Gather(const CellIndex& grid, int64_t cx, int64_t cy, int64_t cz) {
    count = 0, size = 0;
    grid.ForEachRunAround(cx, cy, cz, [&](uint32_t first, uint32_t last) {
      runs[count++] = {first, last};
      size += last - first;
    });
  }
  // The points of the cells around cell c that `sweep` reaches: 27 or 125.
  void Gather(CellIndex::Sweep& sweep, size_t c) {
    count = 0, size = 0;
    sweep.ForEachRunAround(c, [&](uint32_t first, uint32_t last) {
      runs[count++] = {first, last};
      size += last - first;
    });
  }
};

// Per-thread buffers of the selections below.
struct Scratch {
  std::vector<float> d2;
  std::vector<Neighbour> picked;
};

// What a selection found around one point: at most k, all within the radius.
struct Found {
  size_t count = 0;
  float kth_d2_m2 = 0;                 // a squared radius that holds them: the next point's guess
  std::span<const Neighbour> nearest;  // KNearestWithin only
  double distance_sum_m = 0;           // KNearestDistanceSum only
};

// The lanes of a block at j of a run of len that lie in the run.
inline __mmask16 InRun(size_t j, size_t len) {
  return len - j >= kLanes ? __mmask16(0xFFFF) : __mmask16((1u << (len - j)) - 1);
}

// The squared distances from (px, py, pz) to the grid's slots [s, s + 16),
// in the operations GCC contracts SquaredDistances' expression to, so the
// same values as its vectorised forms with FMA.
HAZMAP_AVX512 inline __m512 SquaredDistancesFrom(const CellIndex& grid, size_t s, __m512 px,
                                                 __m512 py, __m512 pz) {
  const __m512 dx = _mm512_sub_ps(_mm512_loadu_ps(grid.x() + s), px),
               dy = _mm512_sub_ps(_mm512_loadu_ps(grid.y() + s), py),
               dz = _mm512_sub_ps(_mm512_loadu_ps(grid.z() + s), pz);
  return _mm512_fmadd_ps(dz, dz, _mm512_fmadd_ps(dx, dx, _mm512_mul_ps(dy, dy)));
}

// The squared distances of SquaredDistances below, counted by a mask's
// population instead of a sum across the lanes of every block.
HAZMAP_AVX512 uint32_t SquaredDistancesAvx512(const CellIndex& grid, const Candidates& c,
                                              const Vector3f& p, float r2, float* d2) {
  const __m512 px = _mm512_set1_ps(p.x()), py = _mm512_set1_ps(p.y()), pz = _mm512_set1_ps(p.z()),
               r = _mm512_set1_ps(r2);
  size_t at = 0;
  uint32_t n = 0;
  for (int k = 0; k < c.count; ++k) {
    const uint32_t first = c.runs[k].first, len = c.runs[k].last - first;
    for (size_t j = 0; j < len; j += kLanes) {
      const __m512 v = SquaredDistancesFrom(grid, first + j, px, py, pz);
      _mm512_storeu_ps(d2 + at + j, v);
      n += uint32_t(_mm_popcnt_u32(_mm512_mask_cmp_ps_mask(InRun(j, len), v, r, _CMP_LE_OQ)));
    }
    at += len;
  }
  return n;
}

// Squared distances from p to the candidates `c` of `grid`, in their order,
// into s.d2; p itself (slot `self`) and the padding to whole lane blocks at
// infinity. Returns the padded count, and in *within how many lie within r2.
__attribute__((always_inline)) inline size_t SquaredDistances(const CellIndex& grid,
                                                              const Candidates& c,
                                                              const Vector3f& p, uint32_t self,
                                                              float r2, Scratch& s,
                                                              size_t* within) {
  const size_t m = (c.size + kLanes - 1) / kLanes * kLanes;
  if (s.d2.size() < m + kLanes) s.d2.resize(m + kLanes);  // a run's last block may overshoot
  float* d2 = s.d2.data();
  const float px = p.x(), py = p.y(), pz = p.z();
  const float *gx = grid.x(), *gy = grid.y(), *gz = grid.z();
  uint32_t n = 0;  // 32-bit lanes: twice as many per vector as size_t
  if (UseAvx512()) {
    n = SquaredDistancesAvx512(grid, c, p, r2, d2);
  } else {
    size_t at = 0;
    for (int r = 0; r < c.count; ++r) {
      const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
      const float *x = gx + first, *y = gy + first, *z = gz + first;
      float* out = d2 + at;
      // Whole blocks, the last one past the run (the next run's block or the
      // padding below overwrites what it wrote there, or nothing reads it):
      // runs hold a dozen points or so, which a loop with a scalar remainder
      // spent mostly in the remainder.
      for (size_t j = 0; j < len; j += kLanes)
        for (size_t l = 0; l < kLanes; ++l) {
          const float dx = x[j + l] - px, dy = y[j + l] - py, dz = z[j + l] - pz;
          const float v = dx * dx + dy * dy + dz * dz;
          out[j + l] = v;
          n += (v <= r2) & (j + l < len);
        }
      at += len;
    }
  }
  size_t at = 0;
  for (int r = 0; r < c.count; ++r) {  // p itself at infinity
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    if (self - first < len) d2[at + self - first] = std::numeric_limits<float>::infinity(), --n;
    at += len;
  }
  for (; at < m; ++at) d2[at] = std::numeric_limits<float>::infinity();
  *within = n;
  return m;
}

// The squared distances from p to those candidates `c` of `grid` within r2
// but p itself (slot `self`), in their order, to d2 (room for the candidates
// and a lane block more); returns how many. A block's are written at once by
// AVX-512's compress.
HAZMAP_AVX512 size_t SquaredDistancesWithinAvx512(const CellIndex& grid, const Candidates& c,
                                                  const Vector3f& p, uint32_t self, float r2,
                                                  float* d2) {
  const __m512 px = _mm512_set1_ps(p.x()), py = _mm512_set1_ps(p.y()), pz = _mm512_set1_ps(p.z()),
               r = _mm512_set1_ps(r2);
  size_t n = 0;
  for (int k = 0; k < c.count; ++k) {
    const uint32_t first = c.runs[k].first, len = c.runs[k].last - first;
    for (size_t j = 0; j < len; j += kLanes) {
      const __m512 v = SquaredDistancesFrom(grid, first + j, px, py, pz);
      __mmask16 in = _mm512_mask_cmp_ps_mask(InRun(j, len), v, r, _CMP_LE_OQ);
      if (self - first - j < kLanes) in &= __mmask16(~(1u << (self - first - j)));
      _mm512_storeu_ps(d2 + n, _mm512_maskz_compress_ps(in, v));
      n += size_t(_mm_popcnt_u32(in));
    }
  }
  return n;
}

// The same into s.d2, padded with infinities to a whole number of lane
// blocks: the selection's counting passes then run over those within reach
// alone, a few blocks where the candidates fill several times as many.
__attribute__((always_inline)) inline size_t SquaredDistancesWithin(const CellIndex& grid,
                                                                    const Candidates& c,
                                                                    const Vector3f& p,
                                                                    uint32_t self, float r2,
                                                                    Scratch& s) {
  size_t n;
  if (UseAvx512()) {
    const size_t m = (c.size + kLanes - 1) / kLanes * kLanes;
    if (s.d2.size() < m + kLanes) s.d2.resize(m + kLanes);
    n = SquaredDistancesWithinAvx512(grid, c, p, self, r2, s.d2.data());
  } else {  // all of them, then those within moved down in place, in order
    size_t within;
    const size_t m = SquaredDistances(grid, c, p, self, r2, s, &within);
    float* d2 = s.d2.data();
    n = 0;
    for (size_t j = 0; j < m; ++j) d2[n] = d2[j], n += d2[j] <= r2;
  }
  std::fill(s.d2.begin() + ptrdiff_t(n), s.d2.begin() + ptrdiff_t(n + kLanes),
            std::numeric_limits<float>::infinity());
  return n;
}

// Over the m (a whole number of lane blocks) squared distances: how many lie
// within r2, and the sum of their roots. The count by the masks' populations:
// the vectoriser's sum across the lanes at the end of every count lay on the
// path from one count to the next.
HAZMAP_AVX512 inline size_t CountWithinAvx512(const float* d2, size_t m, float r2) {
  const __m512 r = _mm512_set1_ps(r2);
  size_t n = 0;
  for (size_t j = 0; j < m; j += kLanes)
    n += size_t(_mm_popcnt_u32(_mm512_cmp_ps_mask(_mm512_loadu_ps(d2 + j), r, _CMP_LE_OQ)));
  return n;
}

__attribute__((always_inline)) inline size_t CountWithin(const float* d2, size_t m, float r2) {
  if (UseAvx512()) return CountWithinAvx512(d2, m, r2);
  uint32_t n = 0;  // 32-bit lanes: twice as many per vector as size_t
  for (size_t j = 0; j < m; ++j) n += d2[j] <= r2;
  return n;
}

__attribute__((always_inline)) inline double RootSumWithin(const float* d2, size_t m, float r2) {
  float lane[kLanes] = {};
  for (size_t j = 0; j < m; j += kLanes)
    for (size_t l = 0; l < kLanes; ++l)  // the min keeps the root finite, to be multiplied by 0
      lane[l] += std::sqrt(std::min(d2[j + l], r2)) * float(d2[j + l] <= r2);
  double s = 0;
  for (float v : lane) s += v;
  return s;
}

// The k nearest of p among the candidates `c` of `grid` within sqrt(r2), in
// no particular order, or all there are within it when fewer than k. p itself
// is the grid's slot `self`, among them.
HAZMAP_SIMD_CLONES Found KNearestWithin(const CellIndex& grid, const Candidates& c,
                                        const Vector3f& p, uint32_t self, float r2, float guess_r2,
                                        size_t k, Scratch& s) {
  size_t n;
  const size_t m = SquaredDistances(grid, c, p, self, r2, s, &n);
  const float* d2 = s.d2.data();
  // Shrink the radius while k still lie within it, until at most 1.5 k are
  // left to choose from: counting is a vectorised pass, choosing is not. On a
  // surface the count grows with the squared radius. The caller's guess (the
  // previous point's k-th distance) usually gets there in one pass.
  float lo = 0;
  const size_t enough = k + k / 2;
  if (guess_r2 > 0 && guess_r2 < r2 && n > enough) {
    const size_t ng = CountWithin(d2, m, guess_r2);
    if (ng < k)
      lo = guess_r2;
    else
      r2 = guess_r2, n = ng;
  }
  for (int step = 0; step < 8 && n > enough; ++step) {
    float t = std::max(r2 * float(1.25 * double(k) / double(n)), lo + 0.25f * (r2 - lo));
    const size_t nt = CountWithin(d2, m, t);
    if (nt < k) {
      lo = t;
    } else {
      r2 = t, n = nt;
    }
  }
  // Gather those within, without branches: their slots for now (in index).
  if (s.picked.size() < m) s.picked.resize(m);
  Neighbour* out = s.picked.data();
  size_t w = 0, at = 0;
  for (int r = 0; r < c.count; ++r) {
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    const float* dr = d2 + at;
    for (uint32_t j = 0; j < len; ++j) {
      out[w].d2_m2 = dr[j], out[w].index = first + j;
      w += dr[j] <= r2;
    }
    at += len;
  }
  // Drop the farthest until k remain: usually a few, cheaper than a
  // selection's unpredictable branches.
  while (w > k) {
    size_t far = 0;
    for (size_t j = 1; j < w; ++j) far = out[j].d2_m2 > out[far].d2_m2 ? j : far;
    out[far] = out[--w];
  }
  Found f;
  f.count = w;
  for (size_t j = 0; j < w; ++j) {
    const uint32_t slot = out[j].index;
    out[j].index = grid.index()[slot];
    out[j].xyz_m = Vector3f(grid.x()[slot], grid.y()[slot], grid.z()[slot]);
    f.kth_d2_m2 = std::max(f.kth_d2_m2, out[j].d2_m2);
  }
  f.nearest = {out, w};
  return f;
}

// The sum of the distances from p to its k nearest as above, without
// choosing them: a squared radius within which exactly k lie is found by
// counting passes alone (regula falsi: on a surface the count grows about
// linearly with the squared radius), then their roots are summed in one.
HAZMAP_SIMD_CLONES Found KNearestDistanceSum(const CellIndex& grid, const Candidates& c,
                                             const Vector3f& p, uint32_t self, float r2,
                                             float guess_r2, size_t k, Scratch& s) {
  // The counting passes run over those within reach alone; the first count
  // is at the guess where it is within reach.
  const size_t within = SquaredDistancesWithin(grid, c, p, self, r2, s);
  const size_t m = (within + kLanes - 1) / kLanes * kLanes;
  float* d2 = s.d2.data();
  Found f;
  float lo = 0, hi = r2;  // fewer than k within lo, at least k within hi
  size_t n_lo = 0, n_hi = within;
  if (guess_r2 > 0 && guess_r2 < r2) {
    const size_t n_first = CountWithin(d2, m, guess_r2);
    if (n_first >= k)
      hi = guess_r2, n_hi = n_first;
    else
      lo = guess_r2, n_lo = n_first;
  }
  if (n_hi <= k) {  // all there are within reach
    f.count = n_hi, f.kth_d2_m2 = hi, f.distance_sum_m = RootSumWithin(d2, m, hi);
    return f;
  }
  for (int step = 0; step < 32 && n_hi > k; ++step) {
    // Aim between the k-th and the next; halve where that makes no progress.
    float t = lo + (hi - lo) * ((float(k - n_lo) + 0.5f) / float(n_hi - n_lo));
    if (step >= 3 || !(t > lo && t < hi)) t = lo + 0.5f * (hi - lo);
    if (!(t > lo && t < hi)) break;  // no float between: ties at the k-th
    const size_t nt = CountWithin(d2, m, t);
    (nt < k ? lo : hi) = t, (nt < k ? n_lo : n_hi) = nt;
  }
  f.count = k, f.kth_d2_m2 = hi;
  if (n_hi == k) {
    f.distance_sum_m = RootSumWithin(d2, m, hi);
    return f;
  }
  // Ties: all within lo, then the nearest of those between lo and hi.
  f.distance_sum_m = RootSumWithin(d2, m, lo);
  size_t r = 0;
  for (size_t j = 0; j < m; ++j)
    if (d2[j] > lo && d2[j] <= hi) d2[r++] = d2[j];  // in place: r <= j
  std::sort(d2, d2 + r);
  for (size_t j = 0; j < k - n_lo; ++j) f.distance_sum_m += std::sqrt(d2[j]);
  return f;
}

// Whether at least k of the candidates `c` other than p itself (the grid's
// slot `self`) lie within sqrt(t2) of p: a count, stopped once it is reached.
// The runs are counted from the middle one (p's row of cells) outwards. The
// count is a mask's population.
HAZMAP_AVX512 bool AtLeastKWithinAvx512(const CellIndex& grid, const Candidates& c,
                                        const Vector3f& p, uint32_t self, float t2, size_t k) {
  const __m512 px = _mm512_set1_ps(p.x()), py = _mm512_set1_ps(p.y()), pz = _mm512_set1_ps(p.z()),
               t = _mm512_set1_ps(t2);
  uint32_t n = 0;
  for (int step = 0; step < c.count; ++step) {
    const int r = c.count / 2 + (step % 2 ? -(step + 1) / 2 : step / 2);
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    for (size_t j = 0; j < len; j += kLanes) {
      const __m512 v = SquaredDistancesFrom(grid, first + j, px, py, pz);
      n += uint32_t(_mm_popcnt_u32(_mm512_mask_cmp_ps_mask(InRun(j, len), v, t, _CMP_LE_OQ)));
    }
    n -= self - first < len;
    if (n >= k) return true;
  }
  return false;
}

// Whether at least k + 1 of the candidates `c` lie within sqrt(t2) of every
// point of the box [lo, hi]: then every point of the box has k others within
// it, whether or not it is one of them. The farthest of a box's points lies
// at most max(|q - lo|, |q - hi|) from q along each axis, and the rounded
// distances grow with their offsets, so a point's own test would pass too.
HAZMAP_AVX512 bool AtLeastKWithinOfBoxAvx512(const CellIndex& grid, const Candidates& c,
                                             const Vector3f& lo, const Vector3f& hi, float t2,
                                             size_t k) {
  constexpr int kMaxAbsNoSign = 0x0B;  // vrangeps: the larger magnitude, its sign cleared
  const __m512 lx = _mm512_set1_ps(lo.x()), ly = _mm512_set1_ps(lo.y()),
               lz = _mm512_set1_ps(lo.z()), hx = _mm512_set1_ps(hi.x()),
               hy = _mm512_set1_ps(hi.y()), hz = _mm512_set1_ps(hi.z()), t = _mm512_set1_ps(t2);
  uint32_t n = 0;
  for (int step = 0; step < c.count; ++step) {
    const int r = c.count / 2 + (step % 2 ? -(step + 1) / 2 : step / 2);
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    for (size_t j = 0; j < len; j += kLanes) {
      const size_t s = first + j;
      const __m512 x = _mm512_loadu_ps(grid.x() + s), y = _mm512_loadu_ps(grid.y() + s),
                   z = _mm512_loadu_ps(grid.z() + s);
      const __m512 dx = _mm512_range_ps(_mm512_sub_ps(x, lx), _mm512_sub_ps(x, hx), kMaxAbsNoSign),
                   dy = _mm512_range_ps(_mm512_sub_ps(y, ly), _mm512_sub_ps(y, hy), kMaxAbsNoSign),
                   dz = _mm512_range_ps(_mm512_sub_ps(z, lz), _mm512_sub_ps(z, hz), kMaxAbsNoSign);
      const __m512 v = _mm512_fmadd_ps(dz, dz, _mm512_fmadd_ps(dx, dx, _mm512_mul_ps(dy, dy)));
      n += uint32_t(_mm_popcnt_u32(_mm512_mask_cmp_ps_mask(InRun(j, len), v, t, _CMP_LE_OQ)));
    }
    if (n > k) return true;
  }
  return false;
}

// The same with the vectoriser's count.
HAZMAP_SIMD_CLONES bool AtLeastKWithinOfBox(const CellIndex& grid, const Candidates& c,
                                            const Vector3f& lo, const Vector3f& hi, float t2,
                                            size_t k) {
  if (UseAvx512()) return AtLeastKWithinOfBoxAvx512(grid, c, lo, hi, t2, k);
  uint32_t n = 0;
  for (int step = 0; step < c.count; ++step) {
    const int r = c.count / 2 + (step % 2 ? -(step + 1) / 2 : step / 2);
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    const float *x = grid.x() + first, *y = grid.y() + first, *z = grid.z() + first;
    for (size_t j = 0; j < len; j += kLanes)
      for (size_t l = 0; l < kLanes; ++l) {
        const float dx = std::max(std::abs(x[j + l] - lo.x()), std::abs(x[j + l] - hi.x())),
                    dy = std::max(std::abs(y[j + l] - lo.y()), std::abs(y[j + l] - hi.y())),
                    dz = std::max(std::abs(z[j + l] - lo.z()), std::abs(z[j + l] - hi.z()));
        n += (dx * dx + dy * dy + dz * dz <= t2) & (j + l < len);
      }
    if (n > k) return true;
  }
  return false;
}

// The same with the vectoriser's count, which sums across a block's lanes.
HAZMAP_SIMD_CLONES bool AtLeastKWithin(const CellIndex& grid, const Candidates& c,
                                       const Vector3f& p, uint32_t self, float t2, size_t k) {
  if (UseAvx512()) return AtLeastKWithinAvx512(grid, c, p, self, t2, k);
  const float px = p.x(), py = p.y(), pz = p.z();
  uint32_t n = 0;
  for (int step = 0; step < c.count; ++step) {
    const int r = c.count / 2 + (step % 2 ? -(step + 1) / 2 : step / 2);
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    const float *x = grid.x() + first, *y = grid.y() + first, *z = grid.z() + first;
    for (size_t j = 0; j < len; j += kLanes)  // whole blocks, as in SquaredDistances
      for (size_t l = 0; l < kLanes; ++l) {
        const float dx = x[j + l] - px, dy = y[j + l] - py, dz = z[j + l] - pz;
        n += (dx * dx + dy * dy + dz * dz <= t2) & (j + l < len);
      }
    n -= self - first < len;
    if (n >= k) return true;
  }
  return false;
}

}  // namespace

Status KNearestOptions::Validate() const {
  const KNearestOptions& o = *this;
  if (o.k < 1 || o.k > 256 || !(o.search_radius_m > 0))
    return InvalidArgument("neighbours: k in [1, 256] and search_radius_m > 0");
  return Status::Ok();
}

Result<KNearestSearch> KNearestSearch::Build(const PointCloud& cloud, const KNearestOptions& o) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  HAZMAP_RETURN_IF_ERROR(CheckVoxelKeyRange(cloud, kMinCell, "neighbours"));
  KNearestSearch search;
  search.options_ = o;
  search.points_ = cloud.size();
  if (cloud.size() == 0) return search;
  // Cells of about k/2 points: the 27 gathered around a point on a surface
  // (which crosses ~9 of them) then hold a few times k candidates, whatever
  // the density. 6 cm suits a 2 cm accumulated scan; denser clouds get smaller
  // cells. At 5 cm (k/3 points a cell) more points needed the 125 cells and
  // the bench cloud's outlier removal took 6 % longer.
  double cell = std::max(kMinCell, std::min(0.06, o.search_radius_m));
  search.fine_.emplace(cloud.xyz_m, cell);
  const double per_cell = double(cloud.size()) / double(search.fine_->cells());
  const double wanted = std::max(2.0, o.k / 2.0);
  if (per_cell > 1.5 * wanted && cell > kMinCell) {
    cell = std::max(kMinCell, cell * std::sqrt(wanted / per_cell));
    search.fine_.emplace(cloud.xyz_m, cell);
  }
  search.cell_m_ = cell;
  // Points whose k-th neighbour may lie beyond the 27 cells search the 125
  // within two cells, then, if it may lie beyond those too, the 27 of a grid
  // whose cells are as large as the search radius: exact, and cheap where
  // points are sparse, which is where this happens. The 125 spare most of
  // the coarse searches: on the `small` clouds one point in seven left the
  // 27, and its coarse search held four times the candidates of the 27. The
  // coarse cells are whole numbers of fine ones, at least the radius wide,
  // grouped from the fine index.
  search.coarse_.emplace(*search.fine_, int(std::ceil(o.search_radius_m / cell)));
  return search;
}

namespace {

// The settle_cell of passes that settle no cell at once: ForEach then
// gathers a cell's candidates only for the points it searches.
struct NoCellSettled {};

}  // namespace

// Calls select(grid, candidates, p, self, r2, guess_r2, k, scratch) -> Found
// for every point p, then emit(i, p, found), from TBB workers: the search the
// passes share. The points of a cell c for which settle_cell(grid, near, c)
// says true, and points i for which skip(i) or settle(grid, near, p, self, i)
// (near: the candidates of its 27 cells, gathered only for points not skipped)
// says true, are not searched. Where the 125 cells around a point hold fewer
// than k within the reach r they surely cover, bound(i, found, r) may settle
// it before the coarse search: its others lie beyond r. A point that settle
// leaves has fewer than k others within unsettled_sparse_m (0: nothing is
// known).
template <typename Skip, typename SettleCell, typename Settle, typename Select, typename Bound,
          typename Emit>
Status KNearestSearch::ForEach(const Interrupter& interrupter, Skip&& skip,
                               SettleCell&& settle_cell, Settle&& settle, Select&& select,
                               Bound&& bound, Emit&& emit, float unsettled_sparse_m) const {
  if (!fine_) return Status::Ok();  // no points
  const KNearestOptions& o = options_;
  const CellIndex& grid = *fine_;
  const CellIndex& coarse = *coarse_;
  const double cell = cell_m_;
  const float r2_max = float(o.search_radius_m * o.search_radius_m);
  const size_t k = size_t(o.k);
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(tbb::blocked_range<size_t>(0, grid.cells(), 256), [&](const auto& range) {
    if (cancelled || interrupter.cancelled()) {
      cancelled = true;
      return;
    }
    Candidates near, wide, far;
    CellIndex::Sweep near_sweep(grid, 1), wide_sweep(grid, 2);
    Scratch scratch;
    for (size_t c = range.begin(); c != range.end(); ++c) {
      int64_t cx, cy, cz;
      UnpackVoxelKey(grid.key(c), &cx, &cy, &cz);
      bool near_gathered = false, wide_gathered = false;
      const Vector3f lo = Vector3f(float(cx), float(cy), float(cz)) * float(cell);
      float guess = 0;
      if constexpr (!std::is_same_v<std::decay_t<SettleCell>, NoCellSettled>) {
        near.Gather(near_sweep, c), near_gathered = true;
        if (settle_cell(grid, near, c)) continue;
      }
      for (uint32_t s = grid.begin(c); s != grid.end(c); ++s) {
        const Vector3f p(grid.x()[s], grid.y()[s], grid.z()[s]);
        const uint32_t i = grid.index()[s];
        if (skip(i)) continue;
        if (!near_gathered) near.Gather(near_sweep, c), near_gathered = true;
        if (settle(grid, near, p, s, i)) continue;
        // The cubes gathered surely cover a ball of these radii around p.
        const float to_face = std::max(
            0.0f,
            std::min((p - lo).minCoeff(), (lo + Vector3f::Constant(float(cell)) - p).minCoeff()));
        const float reach = std::min(float(cell) + to_face, float(o.search_radius_m));
        const float wide_reach = std::min(2 * float(cell) + to_face, float(o.search_radius_m));
        // Where settle has found fewer than k within the reach, the 27
        // cells cannot hold them: the 125 come first. Of the points the
        // outlier removal searches, 99 % went on to the 125.
        Found found;
        if (!(reach <= unsettled_sparse_m && reach < wide_reach))
          found = select(grid, near, p, s, reach * reach, guess, k, scratch);
        if (found.count < k && reach < wide_reach) {
          if (!wide_gathered) wide.Gather(wide_sweep, c), wide_gathered = true;
          found = select(grid, wide, p, s, wide_reach * wide_reach, 0, k, scratch);
          if (found.count < k && bound(i, found, wide_reach)) continue;
        }
        if (found.count < k && wide_reach * wide_reach < r2_max) {  // sparse surroundings
          int64_t qx, qy, qz;
          UnpackVoxelKey(coarse.KeyOf(p), &qx, &qy, &qz);
          far.Gather(coarse, qx, qy, qz);
          const uint32_t self = coarse.FinerCellStart(c) + (s - grid.begin(c));
          found = select(coarse, far, p, self, r2_max, 0, k, scratch);
        }
        // The next point's k-th neighbour lies about as far.
        if (found.count == k) guess = 1.2f * found.kth_d2_m2;
        emit(i, p, found);
      }
    }
  });
  if (cancelled) return Cancelled("neighbour search cancelled");
  return Status::Ok();
}

Status KNearestSearch::Visit(
    const Interrupter& interrupter,
    const std::function<void(uint32_t, const Vector3f&, std::span<const Neighbour>)>& visit) const {
  return ForEach(
      interrupter, [](uint32_t) { return false; }, NoCellSettled{}, [](auto&&...) { return false; },
      KNearestWithin, [](auto&&...) { return false; },
      [&](uint32_t i, const Vector3f& p, const Found& f) { visit(i, p, f.nearest); });
}

namespace {

// The mean distance of a KNearestDistanceSum, the missing neighbours at the radius.
float MeanDistance(const Found& f, const KNearestOptions& o) {
  return float((f.distance_sum_m + double(o.k - int(f.count)) * o.search_radius_m) / o.k);
}

}  // namespace

Status KNearestSearch::MeanDistances(const Interrupter& interrupter, std::span<float> mean_m,
                                     size_t every) const {
  if (every < 1 || mean_m.size() != (points_ + every - 1) / every)
    return InvalidArgument("neighbours: one mean distance per point sampled, every >= 1");
  return ForEach(
      interrupter, [&](uint32_t i) { return i % every != 0; }, NoCellSettled{},
      [](auto&&...) { return false; }, KNearestDistanceSum, [](auto&&...) { return false; },
      [&](uint32_t i, const Vector3f&, const Found& f) {
        mean_m[i / every] = MeanDistance(f, options_);
      });
}

Status KNearestSearch::MarkMeanBeyond(float threshold_m, const Interrupter& interrupter,
                                      std::span<uint8_t> beyond) const {
  if (beyond.size() != points_) return InvalidArgument("neighbours: one mark per point");
  const float t2 = threshold_m * threshold_m;
  const size_t k = size_t(options_.k);
  return ForEach(
      interrupter, [](uint32_t) { return false; },
      [&](const CellIndex& grid, const Candidates& near, size_t c) {
        // k + 1 within the threshold of all of the cell's points: each has k
        // others within it, and their mean is too. A cell of few points is
        // left to their own tests, which decide the same: of a lone point the
        // cell's test is its own, and a cell of 2 or 3 passed it only a third
        // of the time, its count then wasted.
        if (grid.end(c) - grid.begin(c) <= 3) return false;
        Vector3f lo = Vector3f::Constant(std::numeric_limits<float>::max()), hi = -lo;
        for (uint32_t s = grid.begin(c); s != grid.end(c); ++s) {
          const Vector3f p(grid.x()[s], grid.y()[s], grid.z()[s]);
          lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
        }
        if (!AtLeastKWithinOfBox(grid, near, lo, hi, t2, k)) return false;
        for (uint32_t s = grid.begin(c); s != grid.end(c); ++s) beyond[grid.index()[s]] = 0;
        return true;
      },
      [&](const CellIndex& grid, const Candidates& near, const Vector3f& p, uint32_t self,
          uint32_t i) {
        // k within the threshold: their mean is too.
        if (!AtLeastKWithin(grid, near, p, self, t2, k)) return false;
        beyond[i] = 0;
        return true;
      },
      KNearestDistanceSum,
      [&](uint32_t i, const Found& f, float reach_m) {
        // The missing ones lie beyond the reach: their mean is at least this.
        if (f.distance_sum_m + double(k - f.count) * reach_m <= double(k) * threshold_m)
          return false;
        beyond[i] = 1;
        return true;
      },
      [&](uint32_t i, const Vector3f&, const Found& f) {
        beyond[i] = MeanDistance(f, options_) > threshold_m;
      },
      threshold_m);
}

Status VisitKNearest(
    const PointCloud& cloud, const KNearestOptions& o, const Interrupter& interrupter,
    const std::function<void(uint32_t, const Vector3f&, std::span<const Neighbour>)>& visit) {
  HAZMAP_ASSIGN_OR_RETURN(KNearestSearch search, KNearestSearch::Build(cloud, o));
  return search.Visit(interrupter, visit);
}

Status MeanKNearestDistances(const PointCloud& cloud, const KNearestOptions& o,
                             const Interrupter& interrupter, std::span<float> mean_m) {
  if (mean_m.size() != cloud.size())
    return InvalidArgument("neighbours: one mean distance per point");
  HAZMAP_ASSIGN_OR_RETURN(KNearestSearch search, KNearestSearch::Build(cloud, o));
  return search.MeanDistances(interrupter, mean_m);
}

}  // namespace hazmap::spatial
