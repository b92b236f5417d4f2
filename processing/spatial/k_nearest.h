// The exact k nearest of every point within a radius, over a CellIndex: the
// neighbours themselves, their mean distances, and the points whose mean
// distance passes a threshold (outlier removal). Shared by the outlier
// removal and the normals.
#pragma once

#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"
#include "processing/spatial/cell_index.h"

namespace hazmap::spatial {

struct KNearestOptions {
  int k = 16;                     // neighbours per point, [1, 256]
  double search_radius_m = 0.25;  // none farther than this; fewer than k may be found

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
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
