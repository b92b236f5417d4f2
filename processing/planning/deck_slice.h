// A deck of the map as a 2D occupancy grid: cells where the slice above the
// floor holds structure are occupied, cells under observed deckhead or over
// observed floor are free, the rest is unknown. The planning skeleton, compartments and paths work
// on it.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::planning {

struct DeckSliceOptions {
  double floor_z_m = 0.0;      // world z of the deck's walking surface
  double floor_band_m = 0.15;  // points within +-this of the floor are floor
  // The obstacle slice above the floor: 0.6-1.2 m is open in doors and in
  // manholes (sill ~0.45 m), and is where a walking surveyor or a drone moves.
  double slice_min_above_floor_m = 0.6;
  double slice_max_above_floor_m = 1.2;
  double cell_m = 0.05;
  int min_points_per_cell = 2;  // fewer slice points in a cell are noise
  // Columns with points over the slice up to this height (the deckhead,
  // pipes, lintels) lie inside the ship too: a rig-borne lidar sees little of
  // the floor near it, and much of the deckhead.
  double overhead_max_above_floor_m = 3.5;
  double floor_fill_m = 0.25;  // gaps (sparse returns) this wide are filled
  // The rig and its bearer were there: cells this near the walk are free,
  // whatever stray returns (mixed pixels near the sensor) fell in them.
  double walk_clear_radius_m = 0.2;
  // Free space must also be in sight of the walk in the plane: rays from
  // walk positions every view_step_m, view_rays of them, up to view_range_m,
  // stopped by structure. Keeps the unseen insides of machinery out.
  double view_step_m = 1.0;
  int view_rays = 2048;
  double view_range_m = 20.0;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct DeckGrid {
  enum Cell : uint8_t { kUnknown = 0, kFree = 1, kOccupied = 2 };
  Eigen::Vector2d origin_m = Eigen::Vector2d::Zero();  // corner of cell (0, 0)
  double cell_m = 0.05;
  int width = 0, height = 0;
  double floor_z_m = 0, slice_min_z_m = 0, slice_max_z_m = 0;
  std::vector<uint8_t> cells;  // row-major, y rows

  bool Inside(int x, int y) const { return x >= 0 && y >= 0 && x < width && y < height; }
  uint8_t at(int x, int y) const { return cells[size_t(y) * size_t(width) + size_t(x)]; }
  Eigen::Vector2i CellOf(const Eigen::Vector2d& p_m) const;
  Eigen::Vector2d Center(int x, int y) const;
  // The cell's state at p, kUnknown outside the grid.
  uint8_t StateAt(const Eigen::Vector2d& p_m) const;
};

// The z-range of map points SliceDeck needs for these options.
void DeckSliceZRange(const DeckSliceOptions& options, double* z_min_m, double* z_max_m);

// From the map points in DeckSliceZRange (others are ignored) and where the
// rig walked on this deck (xy, world): free space is what the walk sees and
// reaches without crossing structure, so the insides of closed boxes
// (machinery, tanks) and the world outside the hull stay unknown. With no walk given,
// every inside column is free. INVALID_ARGUMENT for bad options, no points,
// or a walk that never reaches free space.
Result<DeckGrid> SliceDeck(const PointCloud& points, const std::vector<Eigen::Vector2d>& walk_xy_m,
                           const DeckSliceOptions& options);

}  // namespace hazmap::planning
