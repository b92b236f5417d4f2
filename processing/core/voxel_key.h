// One 64-bit key per voxel: 21 bits per axis, cell indices in [-2^20, 2^20)
// (+-21 km at 2 cm). Keys order by z, then y, then x.
#pragma once

#include <cmath>
#include <cstdint>

namespace hazmap {

inline constexpr int64_t kVoxelKeyHalf = int64_t{1} << 20;

inline bool InVoxelKeyRange(int64_t cell) { return cell >= -kVoxelKeyHalf && cell < kVoxelKeyHalf; }

// Cells outside the range wrap; callers that may see them check InVoxelKeyRange.
inline uint64_t PackVoxelKey(int64_t x, int64_t y, int64_t z) {
  auto c = [](int64_t v) { return uint64_t(v + kVoxelKeyHalf) & 0x1FFFFF; };
  return c(x) | (c(y) << 21) | (c(z) << 42);
}

inline void UnpackVoxelKey(uint64_t key, int64_t* x, int64_t* y, int64_t* z) {
  *x = int64_t(key & 0x1FFFFF) - kVoxelKeyHalf;
  *y = int64_t((key >> 21) & 0x1FFFFF) - kVoxelKeyHalf;
  *z = int64_t((key >> 42) & 0x1FFFFF) - kVoxelKeyHalf;
}

// std::floor for v well within int64's range, inline: the baseline x86-64
// has no rounding instruction, so std::floor is a call into libm.
inline int64_t FloorToInt64(double v) {
  const int64_t t = int64_t(v);  // towards zero
  return t - int64_t(double(t) > v);
}

// floor(a / b) for b > 0.
inline int64_t FloorDiv(int64_t a, int64_t b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }

// floor(v / cell_m), exactly as computed with the division, from a
// multiplication by inv_cell_m = 1 / cell_m. The product and the rounded
// quotient both lie within a few ulps of the true quotient, so away from a
// cell border their floors agree; near one (within 1e-9 cells and a few
// ulps), and for NaN, the division decides. The registration loop calls this
// per point and iteration; the divisions were 8 % of the frames stage.
inline int64_t CellOf(double v, double cell_m, double inv_cell_m) {
  const double q = v * inv_cell_m;
  const int64_t t = FloorToInt64(q);
  const double frac = q - double(t);
  const double margin = 1e-9 + 1e-15 * std::abs(q);
  if (frac > margin && frac < 1 - margin) return t;
  return FloorToInt64(v / cell_m);
}

// The key of the voxel of edge `voxel_m` that holds p (any 3-vector type).
template <typename Vec>
inline uint64_t VoxelKeyOf(const Vec& p, double voxel_m) {
  const double inv = 1 / voxel_m;
  return PackVoxelKey(CellOf(p.x(), voxel_m, inv), CellOf(p.y(), voxel_m, inv),
                      CellOf(p.z(), voxel_m, inv));
}

}  // namespace hazmap
