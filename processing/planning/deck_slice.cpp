#include "processing/planning/deck_slice.h"

#include <cmath>
#include <deque>
#include <string>

namespace hazmap::planning {

Eigen::Vector2i DeckGrid::CellOf(const Eigen::Vector2d& p_m) const {
  const Eigen::Vector2d c = (p_m - origin_m) / cell_m;
  return {int(std::floor(c.x())), int(std::floor(c.y()))};
}

Eigen::Vector2d DeckGrid::Center(int x, int y) const {
  return origin_m + cell_m * Eigen::Vector2d(x + 0.5, y + 0.5);
}

uint8_t DeckGrid::StateAt(const Eigen::Vector2d& p_m) const {
  const Eigen::Vector2i c = CellOf(p_m);
  return Inside(c.x(), c.y()) ? at(c.x(), c.y()) : uint8_t(kUnknown);
}

Status DeckSliceOptions::Validate() const {
  const DeckSliceOptions& o = *this;
  if (!std::isfinite(o.floor_z_m))
    return InvalidArgument("deck slice: floor_z_m must be a finite height in metres");
  if (!(o.cell_m >= 0.005 && o.cell_m <= 2))
    return InvalidArgument("deck slice: cell_m must be in [0.005, 2] m");
  if (!(o.floor_band_m > 0) || !(o.floor_fill_m >= 0) ||
      !(o.slice_max_above_floor_m > o.slice_min_above_floor_m) ||
      !(o.slice_min_above_floor_m > o.floor_band_m) ||
      !(o.slice_max_above_floor_m < 1e3 && o.overhead_max_above_floor_m < 1e3))
    return InvalidArgument(
        "deck slice: need floor_band_m > 0, floor_fill_m >= 0 and floor_band_m < "
        "slice_min_above_floor_m < slice_max_above_floor_m < 1000");
  return Status::Ok();
}

void DeckSliceZRange(const DeckSliceOptions& o, double* z_min_m, double* z_max_m) {
  *z_min_m = o.floor_z_m - o.floor_band_m;
  *z_max_m = o.floor_z_m + std::max(o.slice_max_above_floor_m, o.overhead_max_above_floor_m);
}

Result<DeckGrid> SliceDeck(const PointCloud& points, const std::vector<Eigen::Vector2d>& walk_xy_m,
                           const DeckSliceOptions& o) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  DeckGrid g;
  g.cell_m = o.cell_m;
  g.floor_z_m = o.floor_z_m;
  g.slice_min_z_m = o.floor_z_m + o.slice_min_above_floor_m;
  g.slice_max_z_m = o.floor_z_m + o.slice_max_above_floor_m;
  double z_lo, z_hi;
  DeckSliceZRange(o, &z_lo, &z_hi);
  auto is_floor = [&](float z) { return std::abs(double(z) - o.floor_z_m) <= o.floor_band_m; };
  auto is_slice = [&](float z) { return z >= g.slice_min_z_m && z <= g.slice_max_z_m; };
  auto is_inside = [&](float z) { return is_floor(z) || (z > g.slice_max_z_m && z <= z_hi); };
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(INFINITY), hi = -lo;
  for (const Eigen::Vector3f& p : points.xyz_m)
    if (is_inside(p.z()) || is_slice(p.z())) {
      lo = lo.cwiseMin(p.head<2>().cast<double>());
      hi = hi.cwiseMax(p.head<2>().cast<double>());
    }
  if (!lo.allFinite())
    return InvalidArgument("deck slice: no map points between " + std::to_string(z_lo) + " and " +
                           std::to_string(z_hi) + " m (a deck with its floor at z = " +
                           std::to_string(o.floor_z_m) + " m); give the deck's floor height");
  // One unknown cell of margin all round, so the free space is always closed.
  g.origin_m = lo - Eigen::Vector2d::Constant(2 * o.cell_m);
  const double width = std::ceil((hi.x() - g.origin_m.x()) / o.cell_m) + 2,
               height = std::ceil((hi.y() - g.origin_m.y()) / o.cell_m) + 2;
  if (width * height > 4e8)  // before the conversion to int, which could overflow
    return InvalidArgument("deck slice: " + std::to_string(width) + " x " + std::to_string(height) +
                           " cells is too many; use a coarser cell_m");
  g.width = int(width), g.height = int(height);
  const size_t n = size_t(g.width) * size_t(g.height);
  std::vector<uint16_t> hits(n, 0);
  std::vector<uint8_t> inside(n, 0);  // the column lies inside the ship
  for (const Eigen::Vector3f& p : points.xyz_m) {
    const bool f = is_inside(p.z()), s = is_slice(p.z());
    if (!f && !s) continue;
    const Eigen::Vector2i c = g.CellOf(p.head<2>().cast<double>());
    const size_t i = size_t(c.y()) * size_t(g.width) + size_t(c.x());
    if (f) inside[i] = 1;
    if (s && hits[i] < UINT16_MAX) ++hits[i];
  }
  g.cells.assign(n, DeckGrid::kUnknown);
  for (size_t i = 0; i < n; ++i)
    if (hits[i] >= o.min_points_per_cell) g.cells[i] = DeckGrid::kOccupied;
  const int r = int(std::floor(o.walk_clear_radius_m / o.cell_m));
  for (const Eigen::Vector2d& p : walk_xy_m) {
    const Eigen::Vector2i c = g.CellOf(p);
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx)
        if (dx * dx + dy * dy <= r * r && g.Inside(c.x() + dx, c.y() + dy)) {
          const size_t i = size_t(c.y() + dy) * size_t(g.width) + size_t(c.x() + dx);
          if (g.cells[i] == DeckGrid::kOccupied) g.cells[i] = DeckGrid::kUnknown;
          inside[i] = 1;
        }
  }
  // Free: under observed deckhead or over observed floor, grown by floor_fill_m through cells that
  // are not occupied (so the fill never crosses a wall).
  const int steps = int(std::floor(o.floor_fill_m / o.cell_m));
  std::deque<std::pair<size_t, int>> queue;
  for (size_t i = 0; i < n; ++i)
    if (inside[i] && g.cells[i] != DeckGrid::kOccupied) {
      g.cells[i] = DeckGrid::kFree;
      queue.emplace_back(i, 0);
    }
  while (!queue.empty()) {
    const auto [i, d] = queue.front();
    queue.pop_front();
    if (d >= steps) continue;
    const int x = int(i % size_t(g.width)), y = int(i / size_t(g.width));
    for (const auto& [dx, dy] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
      if (!g.Inside(x + dx, y + dy)) continue;
      const size_t j = size_t(y + dy) * size_t(g.width) + size_t(x + dx);
      if (g.cells[j] != DeckGrid::kUnknown) continue;
      g.cells[j] = DeckGrid::kFree;
      queue.emplace_back(j, d + 1);
    }
  }
  // In sight of the walk.
  if (!walk_xy_m.empty() && o.view_rays > 0) {
    std::vector<uint8_t> seen(n, 0);
    const int steps_max = int(o.view_range_m / (0.5 * o.cell_m));
    Eigen::Vector2d last(INFINITY, INFINITY);
    for (const Eigen::Vector2d& p : walk_xy_m) {
      if ((p - last).norm() < o.view_step_m) continue;
      last = p;
      for (int k = 0; k < o.view_rays; ++k) {
        const double a = 2 * M_PI * k / o.view_rays;
        const Eigen::Vector2d step = 0.5 * o.cell_m * Eigen::Vector2d(std::cos(a), std::sin(a));
        Eigen::Vector2d q = p;
        for (int t = 0; t < steps_max; ++t, q += step) {
          const Eigen::Vector2i c = g.CellOf(q);
          if (!g.Inside(c.x(), c.y())) break;
          const size_t i = size_t(c.y()) * size_t(g.width) + size_t(c.x());
          if (g.cells[i] == DeckGrid::kOccupied) break;
          seen[i] = 1;
        }
      }
    }
    for (size_t i = 0; i < n; ++i)
      if (g.cells[i] == DeckGrid::kFree && !seen[i]) g.cells[i] = DeckGrid::kUnknown;
  }
  // The margin stays unknown.
  for (int x = 0; x < g.width; ++x)
    g.cells[size_t(x)] = g.cells[size_t(g.height - 1) * size_t(g.width) + size_t(x)] =
        DeckGrid::kUnknown;
  for (int y = 0; y < g.height; ++y)
    g.cells[size_t(y) * size_t(g.width)] =
        g.cells[size_t(y) * size_t(g.width) + size_t(g.width - 1)] = DeckGrid::kUnknown;
  if (walk_xy_m.empty()) return g;
  // Keep the free space the walk reaches.
  std::vector<uint8_t> reached(n, 0);
  std::vector<size_t> stack;
  for (const Eigen::Vector2d& p : walk_xy_m) {
    const Eigen::Vector2i c = g.CellOf(p);
    if (!g.Inside(c.x(), c.y())) continue;
    const size_t i = size_t(c.y()) * size_t(g.width) + size_t(c.x());
    if (g.cells[i] == DeckGrid::kFree && !reached[i]) {
      reached[i] = 1;
      stack.push_back(i);
    }
  }
  if (stack.empty())
    return InvalidArgument("deck slice: the walk never reaches free space on the deck at z = " +
                           std::to_string(o.floor_z_m) + " m; check the floor height");
  while (!stack.empty()) {
    const size_t i = stack.back();
    stack.pop_back();
    const int x = int(i % size_t(g.width)), y = int(i / size_t(g.width));
    for (const auto& [dx, dy] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
      const size_t j = size_t(y + dy) * size_t(g.width) + size_t(x + dx);
      if (g.Inside(x + dx, y + dy) && !reached[j] && g.cells[j] == DeckGrid::kFree) {
        reached[j] = 1;
        stack.push_back(j);
      }
    }
  }
  for (size_t i = 0; i < n; ++i)
    if (g.cells[i] == DeckGrid::kFree && !reached[i]) g.cells[i] = DeckGrid::kUnknown;
  return g;
}

}  // namespace hazmap::planning
