// The density-gradient denoiser's kernels: the density field's sums over a
// window, the ridge test and the paths' climb, each in a portable form
// (denoise.cpp, compiled for AVX-512, AVX2 and the baseline) and an AVX-512
// form (denoise_avx512.cpp) chosen at run time where UseAvx512(). Internal to
// processing/reconstruction.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <utility>
#include <vector>

#include "processing/core/simd_clones.h"
#include "processing/spatial/cell_index.h"

namespace hazmap::reconstruction::detail {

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
                   float* ow);
// The same with AVX-512's compress (denoise_avx512.cpp).
HAZMAP_AVX512 size_t FilterInBoxAvx512(const spatial::CellIndex& bricks, const float* w,
                                       const RunsAround& around, const Vector3f& lo,
                                       const Vector3f& hi, float* ox, float* oy, float* oz,
                                       float* ow);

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

// The AVX-512 forms (denoise_avx512.cpp) of TotalsOverWindow, RidgeDirections
// and ClimbSideBySide (denoise.cpp).
template <bool kDerivatives>
HAZMAP_AVX512 void TotalsOverWindowAvx512(const Near& n, const Vector3f& p, const Kernel& k,
                                          double (&t)[10]);
HAZMAP_AVX512 void RidgeDirectionsAvx512(const FieldBatch& in, double ratio,
                                         float (&dir)[3][FieldBatch::kSize]);
HAZMAP_AVX512 void ClimbAvx512(const PathModel* path, const float* rho0, const Climber* climbers,
                               size_t n, const ClimbRule& rule, double* t_out);

}  // namespace hazmap::reconstruction::detail
