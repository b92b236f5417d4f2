#include "processing/spatial/cell_index.h"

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

uint64_t HashSlot(uint64_t key, int shift) { return (key * 0x9E3779B97F4A7C15ull) >> shift; }

}  // namespace

PointBuckets::PointBuckets(const PointCloud& cloud, double cell) : cell_m(cell) {
  for (uint32_t i = 0; i < cloud.size(); ++i) cells[Key(cloud.xyz_m[i])].push_back(i);
  keys.reserve(cells.size());
  for (const auto& [k, v] : cells) keys.push_back(k);
  std::sort(keys.begin(), keys.end());
}

uint64_t PointBuckets::Key(const Vector3f& p) const { return VoxelKeyOf(p, cell_m); }

const std::vector<uint32_t>* PointBuckets::Find(int64_t x, int64_t y, int64_t z) const {
  auto it = cells.find(PackVoxelKey(x, y, z));
  return it == cells.end() ? nullptr : &it->second;
}

namespace {

// Work split into this many chunks whatever the thread count, so that the
// sort's passes give the same result on any machine.
constexpr size_t kChunks = 16;

size_t ChunkBegin(size_t chunk, size_t n) { return chunk * n / kChunks; }

// Sorts values[0, n) by their bits [low, low + bits), keeping the order of
// equal ones: a least-significant-digit radix sort, a few streaming passes
// where a comparison sort of a million would take several times as long.
// Each pass counts and scatters `chunks` chunks, in parallel when there are
// several; `other` (room for n) holds every other pass. Returns whether the
// sorted values ended in `other`.
bool RadixSort(uint64_t* values, uint64_t* other, size_t n, int low, int bits, size_t chunks) {
  const int passes = (bits + 10) / 11;
  const int digit = passes > 0 ? (bits + passes - 1) / passes : 0;
  const size_t buckets = size_t{1} << digit;
  auto chunk_begin = [&](size_t c) { return c * n / chunks; };
  auto each_chunk = [&](auto&& f) {
    if (chunks == 1)
      f(size_t{0});
    else
      tbb::parallel_for(size_t{0}, chunks, f);
  };
  // offset[chunk * buckets + d]: where the chunk's next value of digit d goes.
  std::vector<uint32_t> offset(chunks * buckets);
  for (int pass = 0; pass < passes; ++pass, low += digit) {
    const uint64_t mask = buckets - 1;
    each_chunk([&](size_t c) {
      uint32_t* count = offset.data() + c * buckets;
      std::fill(count, count + buckets, 0);
      for (size_t i = chunk_begin(c); i != chunk_begin(c + 1); ++i)
        ++count[(values[i] >> low) & mask];
    });
    uint32_t sum = 0;
    for (size_t d = 0; d < buckets; ++d)
      for (size_t c = 0; c < chunks; ++c) sum += std::exchange(offset[c * buckets + d], sum);
    each_chunk([&](size_t c) {
      uint32_t* next = offset.data() + c * buckets;
      for (size_t i = chunk_begin(c); i != chunk_begin(c + 1); ++i) {
        const uint64_t v = values[i];
        other[next[(v >> low) & mask]++] = v;
      }
    });
    std::swap(values, other);
  }
  return passes % 2 == 1;
}

// Sorts the values (cell numbers above 32-bit indices) by their numbers,
// keeping the order of equal ones. The numbers' bits from `layer_bits` up
// are a layer of cells: the values are sorted by layer first, then each
// layer by the bits below, in cache. A scan accumulated in key order comes
// about in the order of its layers already, which makes the first pass a
// stream; sorting all of the bits at once took three passes through memory.
void SortCellNumbers(HugePageVector<uint64_t>& values, int layer_bits, int bits) {
  const size_t n = values.size();
  HugePageVector<uint64_t> other(n);
  const int shift = 32 + layer_bits;
  if (RadixSort(values.data(), other.data(), n, shift, bits - layer_bits, kChunks))
    values.swap(other);
  // Where each layer starts, by chunk.
  std::vector<std::vector<size_t>> starts(kChunks);
  tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
    for (size_t i = ChunkBegin(c, n); i != ChunkBegin(c + 1, n); ++i)
      if (i == 0 || values[i] >> shift != values[i - 1] >> shift) starts[c].push_back(i);
  });
  std::vector<size_t> layer;
  for (const auto& v : starts) layer.insert(layer.end(), v.begin(), v.end());
  layer.push_back(n);
  tbb::parallel_for(size_t{0}, layer.size() - 1, [&](size_t l) {
    const size_t a = layer[l], m = layer[l + 1] - a;
    // A layer holding much of the cloud (a deck) is sorted in parallel itself.
    const size_t chunks = m > n / 8 ? kChunks : 1;
    if (RadixSort(values.data() + a, other.data() + a, m, 32, layer_bits, chunks))
      std::copy(other.begin() + ptrdiff_t(a), other.begin() + ptrdiff_t(a + m),
                values.begin() + ptrdiff_t(a));
  });
}

// Points numbered by CellNumbersAvx512 at a time.
constexpr size_t kNumberBlock = 16;

// The values the constructor's loop below sorts (the point's cell, numbered
// in the box from lo: its layer above bit layer_bits, its cell within the
// layer of nx cells a row below; above the point's index) of
// points [i, end), in blocks of 16, from where VoxelKeyOf's arithmetic is
// exact: up to the first block with a coordinate within CellOf's margin of a
// cell's border, or the last whole block. Returns where it stopped. Computing
// keys one point at a time took a third of the index's build.
HAZMAP_AVX512_BEGIN
HAZMAP_AVX512 size_t CellNumbersAvx512(const Vector3f* xyz, size_t i, size_t end, double cell_m,
                                       const int64_t (&lo)[3], uint64_t nx, int layer_bits,
                                       uint64_t* order) {
  static_assert(sizeof(Vector3f) == 12);
  const __m512d inv = _mm512_set1_pd(1 / cell_m), one = _mm512_set1_pd(1);
  const __m512i half = _mm512_set1_epi64(kVoxelKeyHalf), bits = _mm512_set1_epi64(0x1FFFFF);
  const __m512i x_of =
      _mm512_setr_epi32(0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 33, 36, 39, 42, 45);
  for (; i + kNumberBlock <= end; i += kNumberBlock) {
    const float* f = xyz[i].data();
    const __m512 a = _mm512_loadu_ps(f), b = _mm512_loadu_ps(f + 16), c = _mm512_loadu_ps(f + 32);
    __m512i cells[3][2];  // axis, half of the block
    bool exact = true;
    for (int axis = 0; axis < 3; ++axis) {
      // The axis' 16 coordinates out of the 48 floats: indices 0-31 pick
      // from a and b, then those past 31 from c.
      const __m512i at = _mm512_add_epi32(x_of, _mm512_set1_epi32(axis));
      __m512 v = _mm512_permutex2var_ps(a, at, b);
      v = _mm512_mask_permutexvar_ps(v, _mm512_cmpgt_epi32_mask(at, _mm512_set1_epi32(31)),
                                     _mm512_sub_epi32(at, _mm512_set1_epi32(32)), c);
      for (int h = 0; h < 2; ++h) {
        const __m512d q = _mm512_mul_pd(
            _mm512_cvtps_pd(h == 0 ? _mm512_castps512_ps256(v) : _mm512_extractf32x8_ps(v, 1)),
            inv);
        const __m512d t = _mm512_roundscale_pd(q, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
        const __m512d frac = _mm512_sub_pd(q, t);
        const __m512d margin =
            _mm512_fmadd_pd(_mm512_abs_pd(q), _mm512_set1_pd(1e-15), _mm512_set1_pd(1e-9));
        // As CellOf: the floor stands where the fraction clears the margin.
        const __mmask8 clear = _mm512_cmp_pd_mask(frac, margin, _CMP_GT_OQ) &
                               _mm512_cmp_pd_mask(frac, _mm512_sub_pd(one, margin), _CMP_LT_OQ);
        exact &= clear == 0xFF;
        // The key's wrap, as PackVoxelKey then UnpackVoxelKey.
        const __m512i k = _mm512_sub_epi64(
            _mm512_and_si512(_mm512_add_epi64(_mm512_cvtpd_epi64(t), half), bits), half);
        cells[axis][h] = _mm512_sub_epi64(k, _mm512_set1_epi64(lo[axis]));
      }
    }
    if (!exact) return i;
    const __m512i vnx = _mm512_set1_epi64(int64_t(nx));
    for (int h = 0; h < 2; ++h) {
      const __m512i dense =
          _mm512_or_si512(_mm512_slli_epi64(cells[2][h], unsigned(layer_bits)),
                          _mm512_add_epi64(_mm512_mullo_epi64(cells[1][h], vnx), cells[0][h]));
      const __m512i index = _mm512_add_epi64(_mm512_set1_epi64(int64_t(i + 8 * h)),
                                             _mm512_setr_epi64(0, 1, 2, 3, 4, 5, 6, 7));
      _mm512_storeu_si512(order + i + 8 * h, _mm512_or_si512(_mm512_slli_epi64(dense, 32), index));
    }
  }
  return i;
}

HAZMAP_AVX512_END

// The bounds of the points' coordinates (none when empty).
struct Bounds {
  Vector3f lo = Vector3f::Constant(std::numeric_limits<float>::infinity());
  Vector3f hi = -lo;
};

}  // namespace

void SortByNumber(HugePageVector<uint64_t>& values, int bits) {
  HugePageVector<uint64_t> other(values.size());
  if (RadixSort(values.data(), other.data(), values.size(), 32, bits, kChunks)) values.swap(other);
}

CellIndex::CellIndex(std::span<const Vector3f> xyz, double cell) : cell_m_(cell), factor_(1) {
  const size_t n = xyz.size();
  // Cells numbered within the cloud's box in the keys' order (z, y, x; a
  // layer of z above a power of two), next to each point's index in one
  // 64-bit value: sorting those sorts by key, then index. The box of cells is that of the
  // coordinates: the cell of a coordinate is monotonic in it.
  const Bounds bounds = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, n, 1 << 14), Bounds{},
      [&](const auto& r, Bounds b) {
        for (size_t i = r.begin(); i != r.end(); ++i)
          b.lo = b.lo.cwiseMin(xyz[i]), b.hi = b.hi.cwiseMax(xyz[i]);
        return b;
      },
      [](Bounds a, const Bounds& b) {
        a.lo = a.lo.cwiseMin(b.lo), a.hi = a.hi.cwiseMax(b.hi);
        return a;
      });
  int64_t lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
  // The cells' numbers: a layer of cells (z) above layer_bits, a row (y)
  // of nx cells and the cell in it (x) below; bits in all.
  int layer_bits = 0, bits = 0;
  if (n > 0) {
    UnpackVoxelKey(KeyOf(bounds.lo), &lo[0], &lo[1], &lo[2]);
    UnpackVoxelKey(KeyOf(bounds.hi), &hi[0], &hi[1], &hi[2]);
    auto bits_for = [](double count) {
      int b = 0;
      while (b < 64 && std::ldexp(1.0, b) < count) ++b;
      return b;
    };
    layer_bits = bits_for(double(hi[0] - lo[0] + 1) * double(hi[1] - lo[1] + 1));
    bits = layer_bits + bits_for(double(hi[2] - lo[2] + 1));
  }
  index_.resize(n);
  if (n > 0 && bits <= 32) {
    const uint64_t nx = uint64_t(hi[0] - lo[0] + 1);
    HugePageVector<uint64_t> order(n);
    auto number = [&](size_t i) {
      int64_t c[3];
      UnpackVoxelKey(KeyOf(xyz[i]), &c[0], &c[1], &c[2]);
      const uint64_t dense = uint64_t(c[2] - lo[2]) << layer_bits |
                             (uint64_t(c[1] - lo[1]) * nx + uint64_t(c[0] - lo[0]));
      return dense << 32 | i;
    };
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 14), [&](const auto& r) {
      for (size_t i = r.begin(); i != r.end();) {
        if (UseAvx512())
          i = CellNumbersAvx512(xyz.data(), i, r.end(), cell, lo, nx, layer_bits, order.data());
        for (const size_t stop = std::min(i + kNumberBlock, r.end()); i != stop; ++i)
          order[i] = number(i);
      }
    });
    SortCellNumbers(order, layer_bits, bits);
    // A cell starts where the number changes. The chunks count their
    // starts, then write them at their places.
    auto starts_here = [&](size_t s) { return s == 0 || order[s] >> 32 != order[s - 1] >> 32; };
    std::vector<size_t> first_cell(kChunks + 1, 0);
    tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
      for (size_t s = ChunkBegin(c, n); s != ChunkBegin(c + 1, n); ++s)
        first_cell[c + 1] += starts_here(s);
    });
    for (size_t c = 0; c < kChunks; ++c) first_cell[c + 1] += first_cell[c];
    keys_.resize(first_cell[kChunks]);
    start_.reserve(first_cell[kChunks] + 1);  // the end, pushed by Finish, without a reallocation
    start_.resize(first_cell[kChunks]);
    tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
      size_t at = first_cell[c];
      for (size_t s = ChunkBegin(c, n); s != ChunkBegin(c + 1, n); ++s) {
        index_[s] = uint32_t(order[s]);
        if (!starts_here(s)) continue;
        // The cell's key from its number, not from the point again.
        const uint64_t dense = order[s] >> 32;
        const uint64_t in_layer = dense & ((uint64_t{1} << layer_bits) - 1);
        keys_[at] = PackVoxelKey(int64_t(in_layer % nx) + lo[0], int64_t(in_layer / nx) + lo[1],
                                 int64_t(dense >> layer_bits) + lo[2]);
        start_[at++] = uint32_t(s);
      }
    });
  } else {  // a box too large to number densely
    HugePageVector<std::pair<uint64_t, uint32_t>> order(n);
    for (size_t i = 0; i < n; ++i) order[i] = {KeyOf(xyz[i]), uint32_t(i)};
    tbb::parallel_sort(order.begin(), order.end());
    for (size_t s = 0; s < n; ++s) {
      index_[s] = order[s].second;
      if (s == 0 || order[s].first != order[s - 1].first)
        keys_.push_back(order[s].first), start_.push_back(uint32_t(s));
    }
  }
  x_.resize(n + kRunPadding), y_.resize(n + kRunPadding), z_.resize(n + kRunPadding);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 14), [&](const auto& r) {
    for (size_t s = r.begin(); s != r.end(); ++s) {
      const Vector3f& p = xyz[index_[s]];
      x_[s] = p.x(), y_[s] = p.y(), z_[s] = p.z();
    }
  });
  Finish();
}

CellIndex::CellIndex(const CellIndex& finer, int factor)
    : cell_m_(finer.cell_m_), factor_(finer.factor_ * std::max(1, factor)) {
  const int64_t f = std::max(1, factor);
  const size_t nf = finer.cells(), n = finer.index_.size();
  // Each of finer's cells, in key order: its cell here.
  HugePageVector<std::array<int64_t, 3>> cell(nf);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, nf, 1 << 12), [&](const auto& r) {
    for (size_t c = r.begin(); c != r.end(); ++c) {
      int64_t x, y, z;
      UnpackVoxelKey(finer.keys_[c], &x, &y, &z);
      cell[c] = {FloorDiv(x, f), FloorDiv(y, f), FloorDiv(z, f)};
    }
  });
  // finer's cells sorted by their cells here, as the points are above: the
  // cells numbered densely within their box, next to finer's cell number.
  std::array<int64_t, 3> lo = {0, 0, 0}, hi = {0, 0, 0};
  if (nf > 0) lo = hi = cell[0];
  for (size_t c = 1; c < nf; ++c)
    for (int a = 0; a < 3; ++a)
      lo[a] = std::min(lo[a], cell[c][a]), hi[a] = std::max(hi[a], cell[c][a]);
  double span = 1;
  for (int a = 0; a < 3; ++a) span *= double(hi[a] - lo[a] + 1);
  HugePageVector<uint64_t> order(nf);  // (number here) << 32 | finer's cell
  if (span < 0x1p32) {
    const uint64_t nx = uint64_t(hi[0] - lo[0] + 1), ny = uint64_t(hi[1] - lo[1] + 1);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, nf, 1 << 12), [&](const auto& r) {
      for (size_t c = r.begin(); c != r.end(); ++c) {
        const uint64_t dense =
            (uint64_t(cell[c][2] - lo[2]) * ny + uint64_t(cell[c][1] - lo[1])) * nx +
            uint64_t(cell[c][0] - lo[0]);
        order[c] = dense << 32 | c;
      }
    });
    int bits = 0;
    while (bits < 32 && std::ldexp(1.0, bits) < span) ++bits;
    SortByNumber(order, bits);
  } else {  // a box too large to number densely: number the distinct keys
    HugePageVector<std::pair<uint64_t, uint32_t>> by_key(nf);
    for (size_t c = 0; c < nf; ++c)
      by_key[c] = {PackVoxelKey(cell[c][0], cell[c][1], cell[c][2]), uint32_t(c)};
    tbb::parallel_sort(by_key.begin(), by_key.end());
    uint64_t number = 0;
    for (size_t j = 0; j < nf; ++j) {
      number += j > 0 && by_key[j].first != by_key[j - 1].first;
      order[j] = number << 32 | by_key[j].second;
    }
  }
  // Where each of finer's cells goes, and where the cells here start.
  HugePageVector<uint32_t> at(nf);
  finer_start_.resize(nf);
  uint32_t slots = 0;
  for (size_t j = 0; j < nf; ++j) {
    const size_t c = uint32_t(order[j]);
    at[j] = finer_start_[c] = slots;
    if (j == 0 || order[j] >> 32 != order[j - 1] >> 32)
      keys_.push_back(PackVoxelKey(cell[c][0], cell[c][1], cell[c][2])), start_.push_back(slots);
    slots += finer.start_[c + 1] - finer.start_[c];
  }
  index_.resize(n);
  x_.resize(n + kRunPadding), y_.resize(n + kRunPadding), z_.resize(n + kRunPadding);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, nf, 1 << 10), [&](const auto& r) {
    for (size_t j = r.begin(); j != r.end(); ++j) {
      const size_t c = uint32_t(order[j]), b = finer.start_[c], len = finer.start_[c + 1] - b;
      for (size_t k = 0; k < len; ++k) {  // a few points: a loop, not four calls of memmove
        index_[at[j] + k] = finer.index_[b + k];
        x_[at[j] + k] = finer.x_[b + k], y_[at[j] + k] = finer.y_[b + k];
        z_[at[j] + k] = finer.z_[b + k];
      }
    }
  });
  Finish();
}

void CellIndex::Finish() {
  const size_t n = index_.size();
  start_.push_back(uint32_t(n));
  // Padded by a block of lanes, so that loops over a run's slots read whole
  // blocks: see SquaredDistances.
  std::fill(x_.begin() + n, x_.end(), 0.0f), std::fill(y_.begin() + n, y_.end(), 0.0f);
  std::fill(z_.begin() + n, z_.end(), 0.0f);
}

void CellIndex::BuildTable() const {
  Table& t = *table_;
  int bits = 4;
  while ((size_t{1} << bits) < 2 * keys_.size()) ++bits;
  t.shift = 64 - bits;
  t.slots.assign(size_t{1} << bits, Slot{0, -1});
  const size_t mask = t.slots.size() - 1;
  for (size_t c = 0; c < keys_.size(); ++c) {
    size_t h = HashSlot(keys_[c], t.shift);
    while (t.slots[h].cell >= 0) h = (h + 1) & mask;
    t.slots[h] = {keys_[c], int64_t(c)};
  }
}

CellIndex::Sweep::Sweep(const CellIndex& index, int reach)
    : index_(index), reach_(reach), rows_((2 * reach + 1) * (2 * reach + 1)) {}

void CellIndex::Sweep::Start(uint64_t key) {
  // Keys pack the axes linearly, and CheckVoxelKeyRange keeps cells two away
  // from the range's ends, so a neighbour's key is the centre's plus a
  // constant.
  int r = 0;
  for (int64_t dz = -reach_; dz <= reach_; ++dz)
    for (int64_t dy = -reach_; dy <= reach_; ++dy, ++r) {
      offset_[r] = dz * (int64_t{1} << 42) + dy * (int64_t{1} << 21) - reach_;
      const uint64_t lo = key + uint64_t(offset_[r]);
      cursor_[r] = size_t(std::lower_bound(index_.keys_.begin(), index_.keys_.end(), lo) -
                          index_.keys_.begin());
    }
  started_ = true;
}

namespace {

// From a, which no key of the row from lo precedes: a place at most 16
// before the row's first key (or where it would be). Where the row lies
// farther ahead (a new row of cells, or a sweep that skipped cells), it is
// found by galloping from a: the 125 cells' sweep, called only for cells
// with sparse points, finds its cursors behind at most calls, and searching
// the rest of the keys for each of its 25 rows was a sixth of the sweeps'
// time profiled.
inline size_t CatchUp(const uint64_t* keys, size_t n, uint64_t lo, size_t a) {
  if (a + 16 >= n || keys[a + 16] >= lo) return a;
  size_t behind = a + 16, step = 32;  // keys[behind] < lo
  while (behind + step < n && keys[behind + step] < lo) behind += step, step *= 2;
  return size_t(std::lower_bound(keys + behind + 1, keys + std::min(n, behind + step), lo) - keys);
}

// A sweep's row [lo, hi] of keys: from *at, which no key of the row precedes,
// the row's first key or where it would be (a new *at) and the end of its
// keys (*end), by stepping through the sorted keys.
inline void FindRow(const uint64_t* keys, size_t n, uint64_t lo, uint64_t hi, size_t* at,
                    size_t* end) {
  size_t a = CatchUp(keys, n, lo, *at);
  while (a < n && keys[a] < lo) ++a;
  size_t e = a;
  while (e < n && keys[e] <= hi) ++e;
  *at = a, *end = e;
}

// The same by comparing 8 keys at once: the loops' exits were mispredicted
// branches, half of the sweep's time. A row holds at most 5 keys.
HAZMAP_AVX512 inline void FindRowAvx512(const uint64_t* keys, size_t n, uint64_t lo, uint64_t hi,
                                        size_t* at, size_t* end) {
  size_t a = CatchUp(keys, n, lo, *at);
  if (a + 24 > n) return FindRow(keys, n, lo, hi, at, end);
  const __m512i l = _mm512_set1_epi64(int64_t(lo)), h = _mm512_set1_epi64(int64_t(hi));
  // The row's first key is at most 16 ahead: in this block of 8 or the next.
  const __m512i block = _mm512_loadu_si512(keys + a);
  const __mmask8 before = _mm512_cmplt_epu64_mask(block, l);
  // Usually the row ends within the block too: its end from the same keys,
  // without waiting on a second load.
  const __mmask8 upto = _mm512_cmple_epu64_mask(block, h);
  if (upto != 0xFF) {
    *at = a + size_t(_mm_popcnt_u32(before)), *end = a + size_t(_mm_popcnt_u32(upto));
    return;
  }
  a += size_t(_mm_popcnt_u32(before));
  if (before == 0xFF)
    a += size_t(_mm_popcnt_u32(_mm512_cmplt_epu64_mask(_mm512_loadu_si512(keys + a), l)));
  *at = a;
  *end = a + size_t(_mm_popcnt_u32(_mm512_cmple_epu64_mask(_mm512_loadu_si512(keys + a), h)));
}

// The runs of Sweep::Runs (the arguments its members) by FindRowAvx512: the
// loop of Runs again, in a function compiled for AVX-512 so that
// FindRowAvx512 inlines into it.
HAZMAP_AVX512 int SweepRunsAvx512(const uint64_t* keys, size_t n, const uint32_t* start,
                                  uint64_t key, int rows, int reach, const int64_t* offset,
                                  size_t* cursor, size_t* end, uint32_t* first, uint32_t* last) {
  int runs = 0;
  for (int r = 0; r < rows; ++r) {
    const uint64_t lo = key + uint64_t(offset[r]);
    FindRowAvx512(keys, n, lo, lo + uint64_t(2 * reach), &cursor[r], &end[r]);
    first[runs] = start[cursor[r]], last[runs] = start[end[r]], runs += end[r] > cursor[r];
  }
  return runs;
}

}  // namespace

int CellIndex::Sweep::Runs(size_t c, uint32_t (&first)[25], uint32_t (&last)[25]) {
  const uint64_t key = index_.keys_[c];
  const uint64_t* keys = index_.keys_.data();
  const uint32_t* start = index_.start_.data();
  const size_t n = index_.cells();
  const uint64_t span = uint64_t(2 * reach_);
  int runs = 0;
  if (started_ && key == key_ + 1) {
    // The next cell of a row: each row's cells move on by one, so at most
    // its first leaves and one enters at its end: two tests a row. Here and
    // below a row's run is written whether or not it is empty, and counted
    // if not: a branch on it mispredicted on every surface's edge.
    for (int r = 0; r < rows_; ++r) {
      const uint64_t lo = key + uint64_t(offset_[r]);
      size_t a = cursor_[r], e = end_[r];
      a += a < n && keys[a] < lo;
      e += e < n && keys[e] == lo + span;
      cursor_[r] = a, end_[r] = e;
      first[runs] = start[a], last[runs] = start[e], runs += e > a;
    }
    key_ = key;
    return runs;
  }
  if (!started_) Start(key);
  key_ = key;
  if (UseAvx512())
    return SweepRunsAvx512(keys, n, start, key, rows_, reach_, offset_, cursor_, end_, first, last);
  for (int r = 0; r < rows_; ++r) {
    const uint64_t lo = key + uint64_t(offset_[r]);
    FindRow(keys, n, lo, lo + span, &cursor_[r], &end_[r]);
    first[runs] = start[cursor_[r]], last[runs] = start[end_[r]], runs += end_[r] > cursor_[r];
  }
  return runs;
}

uint64_t CellIndex::KeyOf(const Vector3f& p) const {
  const uint64_t key = VoxelKeyOf(p, cell_m_);
  if (factor_ == 1) return key;
  int64_t x, y, z;
  UnpackVoxelKey(key, &x, &y, &z);
  return PackVoxelKey(FloorDiv(x, factor_), FloorDiv(y, factor_), FloorDiv(z, factor_));
}

int64_t CellIndex::Find(uint64_t key) const {
  const Table& t = *table_;
  std::call_once(table_->built, [this] { BuildTable(); });
  const size_t mask = t.slots.size() - 1;
  for (size_t h = HashSlot(key, t.shift);; h = (h + 1) & mask) {
    const Slot& slot = t.slots[h];
    if (slot.cell < 0 || slot.key == key) return slot.cell;
  }
}

Status CheckVoxelKeyRange(const PointCloud& cloud, double cell, const char* what) {
  // A vectorised pass in parallel first (a NaN or an infinity fails it too),
  // and the exact test, which names the fault, only where it fails or a
  // coordinate lies within float rounding of the limit.
  const float limit = float(double(kVoxelKeyHalf - 2) * cell * (1 - 1e-6));
  const float* v = cloud.xyz_m.empty() ? nullptr : cloud.xyz_m.front().data();
  const bool inside = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, 3 * cloud.xyz_m.size(), 1 << 16), true,
      [&](const auto& r, bool ok) {
        if (!ok) return false;
        int in = 1;
        for (size_t i = r.begin(); i != r.end(); ++i) in &= std::abs(v[i]) <= limit;
        return in != 0;
      },
      [](bool a, bool b) { return a && b; });
  if (inside) return Status::Ok();
  for (const Vector3f& p : cloud.xyz_m) {
    if (!p.allFinite()) return InvalidArgument(std::string(what) + ": a point is not finite");
    if ((p.cast<double>().cwiseAbs().array() / cell >= double(kVoxelKeyHalf - 2)).any())
      return OutOfRange(std::string(what) + ": a point lies outside the voxel key range");
  }
  return Status::Ok();
}

}  // namespace hazmap::spatial
