// Neighbours in a point cloud by hash grids: points bucketed by cell, and the
// exact k nearest of every point within a radius. Shared by the denoiser, the
// outlier removal and the normals.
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

struct KNearestOptions {
  int k = 16;                     // neighbours per point, [1, 256]
  double search_radius_m = 0.25;  // none farther than this; fewer than k may be found
};

struct Neighbour {
  float d2_m2;  // squared distance
  uint32_t index;
  // Its position, read from the search's own arrays (in cell order), which
  // spares the caller a random read of the cloud per neighbour.
  Eigen::Vector3f xyz_m;
};

// The k nearest other points of every point within the radius (fewer where
// there are fewer): exact, whatever the density. Its cell indexes are built
// once, for several passes over the points. Each pass calls back from TBB
// worker threads, points in cell order (not the cloud's), and returns
// CANCELLED when `interrupter` says so.
class KNearestSearch {
 public:
  // Errors: options out of range; points not finite or beyond the key range.
  static Result<KNearestSearch> Build(const PointCloud& cloud, const KNearestOptions& options);

  // Calls visit(i, p, neighbours) once for every point i (p: its position),
  // its neighbours in no particular order.
  Status Visit(const Interrupter& interrupter,
               const std::function<void(uint32_t i, const Eigen::Vector3f& p,
                                        std::span<const Neighbour>)>& visit) const;
  // The mean distance of points to their k nearest, those missing counted at
  // the radius (the statistical outlier removal's measure); faster than
  // Visit, as the neighbours are never chosen one by one. Of every
  // `every`-th point only: mean_m[j] is point j * every's.
  Status MeanDistances(const Interrupter& interrupter, std::span<float> mean_m,
                       size_t every = 1) const;
  // Marks (1) the points whose mean distance as above exceeds threshold_m,
  // the others 0. A point with k others within the threshold is settled by
  // counting them, without a search: most points are, most of them a whole
  // cell at once, by the others within it of all of the cell's points. One with fewer than k
  // within the 125 cells around it is settled beyond when those and the
  // missing ones at the cells' reach already pass it, without the coarse
  // search: most outliers are.
  Status MarkMeanBeyond(float threshold_m, const Interrupter& interrupter,
                        std::span<uint8_t> beyond) const;

 private:
  template <typename Skip, typename SettleCell, typename Settle, typename Select, typename Bound,
            typename Emit>
  Status ForEach(const Interrupter& interrupter, Skip&& skip, SettleCell&& settle_cell,
                 Settle&& settle, Select&& select, Bound&& bound, Emit&& emit,
                 float unsettled_sparse_m = 0) const;

  KNearestOptions options_;
  size_t points_ = 0;
  double cell_m_ = 0;
  std::optional<CellIndex> fine_;    // cells of about k/2 points
  std::optional<CellIndex> coarse_;  // cells as large as the radius, for sparse parts
};

// One pass of a KNearestSearch built for it.
Status VisitKNearest(const PointCloud& cloud, const KNearestOptions& options,
                     const Interrupter& interrupter,
                     const std::function<void(uint32_t i, const Eigen::Vector3f& p,
                                              std::span<const Neighbour>)>& visit);
Status MeanKNearestDistances(const PointCloud& cloud, const KNearestOptions& options,
                             const Interrupter& interrupter, std::span<float> mean_m);

}  // namespace hazmap::spatial
