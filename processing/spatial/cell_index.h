// Points by cubic cell: bucketed (PointBuckets), or sorted by cell with their
// coordinates in arrays for the hot neighbour loops (CellIndex), and the
// radix sort both use. Shared by the denoiser, the neighbour search, fusion
// and the normals.
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <unordered_map>
#include <vector>

#include "processing/core/huge_pages.h"
#include "processing/core/status.h"
#include "processing/core/types.h"
#include "processing/core/voxel_key.h"

namespace hazmap::spatial {

// Points bucketed by a cubic cell; keys sorted, so iteration is deterministic.
struct PointBuckets {
  PointBuckets(const PointCloud& cloud, double cell_m);
  uint64_t Key(const Eigen::Vector3f& p) const;
  const std::vector<uint32_t>* Find(int64_t x, int64_t y, int64_t z) const;

  std::unordered_map<uint64_t, std::vector<uint32_t>> cells;
  std::vector<uint64_t> keys;
  double cell_m;
};

// Points sorted by cubic cell, for the hot neighbour loops: a cell's points
// are contiguous and their coordinates held as separate x, y, z arrays (the
// distance loops vectorise); cells are found by key in an open-addressing
// table (built on the first Find) or swept in order. Built in parallel; the
// order (by key, then index) is deterministic.
class CellIndex {
 public:
  // The coordinate arrays hold this many slots past the last point, so that
  // vector loops may read a whole block past a run's end.
  static constexpr size_t kRunPadding = 16;
  CellIndex(std::span<const Eigen::Vector3f> xyz_m, double cell_m);
  // The points of `finer` in cells `factor` (>= 1) of its cells wide: a
  // point's cell is its cell in `finer`, divided by factor and rounded down,
  // and KeyOf agrees. Sorts finer's cells rather than the points, so it costs
  // half of indexing the points afresh. Within a cell, the points come in the
  // order of their cells in `finer`.
  CellIndex(const CellIndex& finer, int factor);

  size_t cells() const { return keys_.size(); }
  uint64_t key(size_t c) const { return keys_[c]; }
  uint64_t KeyOf(const Eigen::Vector3f& p) const;
  int64_t Find(uint64_t key) const;  // the cell with this key, or -1
  // Cell c's points are the slots [begin(c), end(c)) of the arrays below.
  uint32_t begin(size_t c) const { return start_[c]; }
  uint32_t end(size_t c) const { return start_[c + 1]; }
  const float* x() const { return x_.data(); }
  const float* y() const { return y_.data(); }
  const float* z() const { return z_.data(); }
  const uint32_t* index() const { return index_.data(); }  // the slot's point in the cloud
  // Made from a finer index: the slot here of the first point of finer's cell
  // c (its others follow in order).
  uint32_t FinerCellStart(size_t c) const { return finer_start_[c]; }
  // Calls f(first, last) with the slots of the cells within `reach` cells of
  // cell (cx, cy, cz) (27 with reach 1): one run per row along x (at most
  // (2 reach + 1)^2), since a row's cells have consecutive keys and so
  // consecutive slots. The next cell of a row is checked in place before it is
  // looked up.
  template <typename F>
  void ForEachRunAround(int64_t cx, int64_t cy, int64_t cz, F&& f, int reach = 1) const;

  // The same runs for cells visited in ascending order, found by cursors
  // that only move forward through the sorted keys (one per row) instead of
  // by hashing: the lookups become a stream through memory.
  class Sweep {
   public:
    Sweep(const CellIndex& index, int reach);  // reach: 1 or 2
    // c at least the previous call's.
    template <typename F>
    void ForEachRunAround(size_t c, F&& f);
    // The same runs, [first[r], last[r]) for r below the count returned.
    int Runs(size_t c, uint32_t (&first)[25], uint32_t (&last)[25]);

   private:
    const CellIndex& index_;
    int reach_, rows_;
    int64_t offset_[25];  // the key of the row's first cell less the centre's
    size_t cursor_[25];   // no cell before it is in the row any more
    size_t end_[25];      // the end of the row's cells at the last call
    uint64_t key_ = 0;    // the last call's cell
    bool started_ = false;
    void Start(uint64_t key);
  };

 private:
  double cell_m_;   // the points' cells: KeyOf's, before the factor
  int64_t factor_;  // the cells of cell_m_ a side of this index's cells
  HugePageVector<uint64_t> keys_;
  HugePageVector<uint32_t> start_;
  HugePageVector<float> x_, y_, z_;
  HugePageVector<uint32_t> index_;
  HugePageVector<uint32_t> finer_start_;  // made from a finer index: see FinerCellStart
  struct Slot {
    uint64_t key;
    int64_t cell;  // -1: empty
  };
  // The table of keys, built by the first Find: most indexes are only swept,
  // and building it took as long as sorting the cells.
  struct Table {
    std::once_flag built;
    HugePageVector<Slot> slots;
    int shift = 64;
  };
  std::unique_ptr<Table> table_ = std::make_unique<Table>();

  // The cells' end and the coordinates' padding.
  void Finish();
  void BuildTable() const;
};

template <typename F>
void CellIndex::ForEachRunAround(int64_t cx, int64_t cy, int64_t cz, F&& f, int reach) const {
  for (int64_t dz = -reach; dz <= reach; ++dz)
    for (int64_t dy = -reach; dy <= reach; ++dy) {
      int64_t c = -1, first = -1;
      for (int64_t dx = -reach; dx <= reach; ++dx) {
        const uint64_t key = PackVoxelKey(cx + dx, cy + dy, cz + dz);
        const int64_t at =
            c >= 0 && size_t(c + 1) < cells() && keys_[size_t(c + 1)] == key ? c + 1 : Find(key);
        if (at < 0) continue;
        c = at;
        if (first < 0) first = at;
      }
      if (first >= 0) f(start_[size_t(first)], start_[size_t(c) + 1]);
    }
}

template <typename F>
void CellIndex::Sweep::ForEachRunAround(size_t c, F&& f) {
  uint32_t first[25], last[25];
  const int runs = Runs(c, first, last);
  for (int r = 0; r < runs; ++r) f(first[r], last[r]);
}

// Sorts the values by their bits [32, 32 + bits) (a number above a 32-bit
// payload), keeping the order of equal ones: a parallel radix sort.
void SortByNumber(HugePageVector<uint64_t>& values, int bits);

// Finite points whose cells at `cell_m` fit the voxel key; else the error.
Status CheckVoxelKeyRange(const PointCloud& cloud, double cell_m, const char* what);

}  // namespace hazmap::spatial
