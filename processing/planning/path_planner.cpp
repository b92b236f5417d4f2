#include "processing/planning/path_planner.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <queue>
#include <string>

namespace hazmap::planning {
namespace {

// Squared distance transform of one line (Felzenszwalb & Huttenlocher 2012).
// d[q] = min_p (q - p)^2 + f[p], arg[q] = that p.
void Transform1D(const std::vector<double>& f, std::vector<double>& d, std::vector<int>& arg,
                 std::vector<int>& v, std::vector<double>& z) {
  const int n = int(f.size());
  int k = 0;
  v[0] = 0;
  z[0] = -INFINITY;
  z[1] = INFINITY;
  for (int q = 1; q < n; ++q) {
    double s;
    while (true) {
      s = ((f[size_t(q)] + double(q) * q) -
           (f[size_t(v[size_t(k)])] + double(v[size_t(k)]) * v[size_t(k)])) /
          (2.0 * (q - v[size_t(k)]));
      if (s > z[size_t(k)] || k == 0) break;
      --k;
    }
    if (s <= z[size_t(k)]) {  // k == 0 and the new parabola covers it
      v[0] = q;
      z[0] = -INFINITY;
      z[1] = INFINITY;
      continue;
    }
    ++k;
    v[size_t(k)] = q;
    z[size_t(k)] = s;
    z[size_t(k) + 1] = INFINITY;
  }
  k = 0;
  for (int q = 0; q < n; ++q) {
    while (z[size_t(k) + 1] < q) ++k;
    const double dq = q - v[size_t(k)];
    d[size_t(q)] = dq * dq + f[size_t(v[size_t(k)])];
    arg[size_t(q)] = v[size_t(k)];
  }
}

}  // namespace

double ClearanceMap::At(const Eigen::Vector2d& p_m) const {
  const Eigen::Vector2i c = grid->CellOf(p_m);
  if (!grid->Inside(c.x(), c.y()) || grid->at(c.x(), c.y()) != DeckGrid::kFree) return -1;
  double best = INFINITY;
  for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
      if (!grid->Inside(c.x() + dx, c.y() + dy)) continue;
      const int32_t k = nearest[size_t(c.y() + dy) * size_t(grid->width) + size_t(c.x() + dx)];
      if (k < 0) continue;
      best = std::min(best, (grid->Center(k % grid->width, k / grid->width) - p_m).norm());
    }
  return best - 0.5 * std::sqrt(2.0) * grid->cell_m;
}

bool ClearanceMap::SegmentClear(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                                double clearance) const {
  const double len = (b - a).norm();
  const int steps = std::max(1, int(std::ceil(len / (0.5 * grid->cell_m))));
  for (int i = 0; i <= steps; ++i)
    if (At(a + (b - a) * (double(i) / steps)) < clearance) return false;
  return true;
}

ClearanceMap ComputeClearance(const DeckGrid& grid) {
  ClearanceMap out;
  out.grid = &grid;
  const int w = grid.width, h = grid.height;
  const size_t m = size_t(std::max(w, h));
  std::vector<double> f(m), d(m), z(m + 1);
  std::vector<int> v(m), arg(m);
  // Rows: the nearest non-free column in each row; then columns: the row.
  std::vector<double> d2(size_t(w) * size_t(h));
  std::vector<int> col(d2.size());
  for (int y = 0; y < h; ++y) {
    f.resize(size_t(w));
    d.resize(size_t(w));
    arg.resize(size_t(w));
    for (int x = 0; x < w; ++x) f[size_t(x)] = grid.at(x, y) == DeckGrid::kFree ? 1e30 : 0.0;
    Transform1D(f, d, arg, v, z);
    for (int x = 0; x < w; ++x) {
      d2[size_t(y) * size_t(w) + size_t(x)] = d[size_t(x)];
      col[size_t(y) * size_t(w) + size_t(x)] = arg[size_t(x)];
    }
  }
  out.clearance_m.resize(d2.size());
  out.nearest.assign(d2.size(), -1);
  const double half_diag = 0.5 * std::sqrt(2.0) * grid.cell_m;
  for (int x = 0; x < w; ++x) {
    f.resize(size_t(h));
    d.resize(size_t(h));
    arg.resize(size_t(h));
    for (int y = 0; y < h; ++y) f[size_t(y)] = d2[size_t(y) * size_t(w) + size_t(x)];
    Transform1D(f, d, arg, v, z);
    for (int y = 0; y < h; ++y) {
      const size_t i = size_t(y) * size_t(w) + size_t(x);
      const bool reachable = d[size_t(y)] < 1e29;
      if (reachable)
        out.nearest[i] =
            int32_t(arg[size_t(y)] * w + col[size_t(arg[size_t(y)]) * size_t(w) + size_t(x)]);
      out.clearance_m[i] = grid.cells[i] == DeckGrid::kFree && reachable
                               ? float(std::sqrt(d[size_t(y)]) * grid.cell_m - half_diag)
                               : -1.0f;
    }
  }
  return out;
}

Status PathOptions::Validate() const {
  const PathOptions& o = *this;
  if (!(o.clearance_m >= 0) || !(o.map_margin_m >= 0) || !(o.connect_radius_m > 0) ||
      o.connect_candidates < 1)
    return InvalidArgument(
        "plan path: need clearance_m >= 0, map_margin_m >= 0, connect_radius_m > 0, "
        "connect_candidates >= 1");
  return Status::Ok();
}

Result<PlannedPath> PlanPath(const DeckGrid& grid, const ClearanceMap& clearance, const Skeleton& s,
                             const Eigen::Vector2d& start, const Eigen::Vector2d& goal,
                             const PathOptions& o) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  const double need = o.clearance_m + o.map_margin_m;
  auto where = [](const Eigen::Vector2d& p) {
    return "(" + std::to_string(p.x()) + ", " + std::to_string(p.y()) + ")";
  };
  for (const auto& [p, name] : {std::pair{start, "start"}, {goal, "goal"}}) {
    if (grid.StateAt(p) != DeckGrid::kFree)
      return InvalidArgument(std::string("plan path: the ") + name + " " + where(p) +
                             " is not in the deck's observed free space");
    if (clearance.At(p) < need)
      return NotFound(std::string("plan path: the ") + name + " " + where(p) + " has " +
                      std::to_string(clearance.At(p)) + " m clearance, less than the " +
                      std::to_string(need) + " m asked (clearance and map margin)");
  }
  const uint32_t n = uint32_t(s.nodes.size()), kStart = n, kGoal = n + 1;
  std::vector<std::vector<std::pair<uint32_t, double>>> adj(n + 2);
  // Edges the clearance map also finds clear, so every part of the path is
  // judged by the same (conservative) measure.
  for (const SkeletonEdge& e : s.edges)
    if (e.clearance_m >= need &&
        clearance.SegmentClear(s.nodes[e.a].xy_m, s.nodes[e.b].xy_m, need)) {
      adj[e.a].emplace_back(e.b, e.length_m);
      adj[e.b].emplace_back(e.a, e.length_m);
    }
  auto connect = [&](const Eigen::Vector2d& p, uint32_t id) {
    std::vector<std::pair<double, uint32_t>> near;
    for (uint32_t i = 0; i < n; ++i) {
      const double d = (s.nodes[i].xy_m - p).norm();
      if (d <= o.connect_radius_m && s.nodes[i].clearance_m >= need) near.emplace_back(d, i);
    }
    std::sort(near.begin(), near.end());
    int joined = 0;
    for (const auto& [d, i] : near) {
      if (joined >= o.connect_candidates) break;
      if (!clearance.SegmentClear(p, s.nodes[i].xy_m, need)) continue;
      adj[id].emplace_back(i, d);
      adj[i].emplace_back(id, d);
      ++joined;
    }
    return joined;
  };
  PlannedPath out;
  auto pos = [&](uint32_t i) { return i == kStart ? start : i == kGoal ? goal : s.nodes[i].xy_m; };
  if (clearance.SegmentClear(start, goal, need)) {
    adj[kStart].emplace_back(kGoal, (goal - start).norm());
  } else {
    if (connect(start, kStart) == 0)
      return NotFound("plan path: no skeleton node with " + std::to_string(o.clearance_m) +
                      " m clearance is in clear sight of the start " + where(start));
    if (connect(goal, kGoal) == 0)
      return NotFound("plan path: no skeleton node with " + std::to_string(o.clearance_m) +
                      " m clearance is in clear sight of the goal " + where(goal));
  }
  // A* with the straight-line distance to the goal.
  std::vector<double> g(n + 2, INFINITY);
  std::vector<uint32_t> from(n + 2, UINT32_MAX);
  using Item = std::pair<double, uint32_t>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> open;
  g[kStart] = 0;
  open.emplace((goal - start).norm(), kStart);
  while (!open.empty()) {
    const auto [f, u] = open.top();
    open.pop();
    if (f > g[u] + (goal - pos(u)).norm() + 1e-9) continue;
    ++out.nodes_expanded;
    if (u == kGoal) break;
    for (const auto& [v, w] : adj[u])
      if (g[u] + w < g[v]) {
        g[v] = g[u] + w;
        from[v] = u;
        open.emplace(g[v] + (goal - pos(v)).norm(), v);
      }
  }
  if (!std::isfinite(g[kGoal]))
    return NotFound("plan path: the goal " + where(goal) + " is not reachable from the start " +
                    where(start) + " with " + std::to_string(o.clearance_m) +
                    " m clearance on this deck");
  for (uint32_t v = kGoal; v != UINT32_MAX; v = from[v]) out.route_m.push_back(pos(v));
  std::reverse(out.route_m.begin(), out.route_m.end());
  // String pulling: from each kept point, the farthest route point in clear sight.
  out.waypoints_m = {out.route_m.front()};
  if (o.smooth) {
    size_t i = 0;
    while (i + 1 < out.route_m.size()) {
      size_t j = i + 1;
      while (j + 1 < out.route_m.size() &&
             clearance.SegmentClear(out.route_m[i], out.route_m[j + 1], need))
        ++j;
      out.waypoints_m.push_back(out.route_m[j]);
      i = j;
    }
  } else {
    out.waypoints_m = out.route_m;
  }
  out.min_clearance_m = INFINITY;
  for (size_t k = 1; k < out.waypoints_m.size(); ++k) {
    const Eigen::Vector2d a = out.waypoints_m[k - 1], b = out.waypoints_m[k];
    out.length_m += (b - a).norm();
    const int steps = std::max(1, int(std::ceil((b - a).norm() / (0.5 * grid.cell_m))));
    for (int t = 0; t <= steps; ++t)
      out.min_clearance_m =
          std::min(out.min_clearance_m, clearance.At(a + (b - a) * (double(t) / steps)));
  }
  if (out.waypoints_m.size() == 1) out.min_clearance_m = clearance.At(start);
  return out;
}

Result<MultiDeckPath> PlanAcrossDecks(const PlanningDeck& from, const PlanningDeck& to,
                                      const std::vector<StampedPose>& walk,
                                      const Eigen::Vector2d& start, const Eigen::Vector2d& goal,
                                      const PathOptions& o) {
  const DeckGrid &a = *from.grid, &b = *to.grid;
  // Deck bands: floor to the next 3.5 m up, as the slice's overhead band.
  auto on = [](const DeckGrid& g, const Eigen::Vector3d& p) {
    return p.z() > g.floor_z_m && p.z() < g.floor_z_m + 2.9;
  };
  // The walk's crossings: the last pose on `from` before it is next on `to`.
  struct Crossing {
    size_t leave, arrive;
  };
  std::vector<Crossing> crossings;
  constexpr size_t kNone = SIZE_MAX;
  size_t last_from = kNone;
  for (size_t i = 0; i < walk.size(); ++i) {
    const Eigen::Vector3d p = walk[i].T_world_lidar.translation();
    if (on(a, p)) last_from = i;
    if (on(b, p) && last_from != kNone) {
      // One crossing per place: skip those within 2 m of one kept.
      const Eigen::Vector3d l = walk[last_from].T_world_lidar.translation();
      bool seen = false;
      for (const Crossing& c : crossings)
        seen = seen || (walk[c.leave].T_world_lidar.translation() - l).norm() < 2.0;
      if (!seen) crossings.push_back({last_from, i});
      last_from = kNone;
    }
  }
  if (crossings.empty())
    return NotFound("plan across decks: the walk never went from the deck at z " +
                    std::to_string(a.floor_z_m) + " m to the one at z " +
                    std::to_string(b.floor_z_m) + " m, so the map does not connect them");
  std::optional<MultiDeckPath> best;
  Status last = NotFound("plan across decks: no crossing of the walk is reachable");
  for (const Crossing& c : crossings) {
    const Eigen::Vector2d leave = walk[c.leave].T_world_lidar.translation().head<2>();
    const Eigen::Vector2d arrive = walk[c.arrive].T_world_lidar.translation().head<2>();
    Result<PlannedPath> first = PlanPath(a, *from.clearance, *from.skeleton, start, leave, o);
    if (!first.ok()) {
      last = first.status();
      continue;
    }
    Result<PlannedPath> second = PlanPath(b, *to.clearance, *to.skeleton, arrive, goal, o);
    if (!second.ok()) {
      last = second.status();
      continue;
    }
    MultiDeckPath m;
    const double za = 0.5 * (a.slice_min_z_m + a.slice_max_z_m);
    const double zb = 0.5 * (b.slice_min_z_m + b.slice_max_z_m);
    for (const Eigen::Vector2d& p : first->waypoints_m)
      m.waypoints_m.emplace_back(p.x(), p.y(), za);
    for (size_t i = c.leave; i <= c.arrive; ++i) {
      const Eigen::Vector3d p = walk[i].T_world_lidar.translation();
      if (i > c.leave) m.climb_length_m += (p - walk[i - 1].T_world_lidar.translation()).norm();
    }
    // The climb as the rig went, some 20 points of it.
    for (size_t i = c.leave; i <= c.arrive; i += std::max<size_t>(1, (c.arrive - c.leave) / 20))
      m.waypoints_m.push_back(walk[i].T_world_lidar.translation());
    for (const Eigen::Vector2d& p : second->waypoints_m)
      m.waypoints_m.emplace_back(p.x(), p.y(), zb);
    m.length_m = first->length_m + m.climb_length_m + second->length_m;
    m.from_deck = std::move(first).value();
    m.to_deck = std::move(second).value();
    if (!best || m.length_m < best->length_m) best = std::move(m);
  }
  if (!best) return last;
  return std::move(best).value();
}

}  // namespace hazmap::planning
