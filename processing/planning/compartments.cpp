#include "processing/planning/compartments.h"

#include <algorithm>
#include <deque>
#include <map>
#include <numeric>
#include <set>

namespace hazmap::planning {
namespace {

uint32_t Find(std::vector<uint32_t>& parent, uint32_t i) {
  while (parent[i] != i) i = parent[i] = parent[parent[i]];
  return i;
}

// A clearance (to site centres, less the correction) as the clear width of
// the gap it spans: sites are cell centres, surfaces half a cell nearer.
double GapWidth(const Skeleton& s, const DeckGrid& grid, double clearance) {
  return 2 * (clearance + s.site_correction_m - 0.5 * grid.cell_m);
}

// One pass: rooms from the cores not banned, the narrow stretches between
// them, and each free cell's room. False when there is no room at all.
bool Solve(const DeckGrid& grid, const Skeleton& s, const CompartmentOptions& o,
           std::vector<uint32_t>& parent, const std::vector<uint8_t>& wide,
           const std::vector<double>& core_widest, const std::vector<uint8_t>& banned,
           DeckCompartments* out, std::vector<uint32_t>* root_of_room) {
  const size_t n = s.nodes.size();
  std::vector<uint32_t> room_of(n, 0);
  std::map<uint32_t, uint32_t> room_id;
  for (size_t i = 0; i < n; ++i) {
    if (!wide[i]) continue;
    const uint32_t r = Find(parent, uint32_t(i));
    if (core_widest[r] < o.min_room_clearance_m || banned[r]) continue;
    auto [it, fresh] = room_id.try_emplace(r, uint32_t(room_id.size() + 1));
    if (fresh) root_of_room->push_back(r);
    room_of[i] = it->second;
  }
  // Narrow stretches: components of the non-room skeleton, with the rooms they
  // touch and their narrowest point. An edge straight from one room to
  // another that narrows on the way is such a stretch on its own.
  std::vector<uint32_t> narrow(n);
  std::iota(narrow.begin(), narrow.end(), 0u);
  for (const SkeletonEdge& e : s.edges)
    if (room_of[e.a] == 0 && room_of[e.b] == 0) narrow[Find(narrow, e.a)] = Find(narrow, e.b);
  struct Stretch {
    std::set<uint32_t> rooms;
    double clearance = INFINITY;
    Eigen::Vector2d at = Eigen::Vector2d::Zero();
  };
  std::map<int64_t, Stretch> stretches;  // by narrow root, or -1 - edge for room-to-room edges
  auto narrowest = [](Stretch& st, double c, const Eigen::Vector2d& p) {
    if (c < st.clearance) {
      st.clearance = c;
      st.at = p;
    }
  };
  for (uint32_t k = 0; k < s.edges.size(); ++k) {
    const SkeletonEdge& e = s.edges[k];
    const uint32_t ra = room_of[e.a], rb = room_of[e.b];
    if (ra != 0 && rb != 0) {
      if (ra != rb && GapWidth(s, grid, e.clearance_m) < o.max_opening_width_m) {
        Stretch& st = stretches[-1 - int64_t(k)];
        st.rooms = {ra, rb};
        narrowest(st, e.clearance_m, e.narrowest_m);
      }
      continue;
    }
    Stretch& st = stretches[Find(narrow, ra == 0 ? e.a : e.b)];
    if (ra != 0) st.rooms.insert(ra);
    if (rb != 0) st.rooms.insert(rb);
    narrowest(st, e.clearance_m, e.narrowest_m);
  }
  for (size_t i = 0; i < n; ++i)
    if (room_of[i] == 0) {
      auto it = stretches.find(Find(narrow, uint32_t(i)));
      if (it != stretches.end()) narrowest(it->second, s.nodes[i].clearance_m, s.nodes[i].xy_m);
    }
  for (const auto& [key, st] : stretches) {
    if (st.rooms.size() < 2) continue;
    const uint32_t first = *st.rooms.begin();
    for (auto it = std::next(st.rooms.begin()); it != st.rooms.end(); ++it)
      out->openings.push_back(
          {uint32_t(out->openings.size() + 1), st.at, GapWidth(s, grid, st.clearance), first, *it});
  }

  // Cells: each free cell to the room reached first from the rooms' skeleton.
  out->cell_compartment.assign(grid.cells.size(), 0);
  std::deque<size_t> queue;
  for (size_t i = 0; i < n; ++i) {
    if (room_of[i] == 0) continue;
    const Eigen::Vector2i c = grid.CellOf(s.nodes[i].xy_m);
    if (!grid.Inside(c.x(), c.y())) continue;
    const size_t at = size_t(c.y()) * size_t(grid.width) + size_t(c.x());
    if (out->cell_compartment[at] != 0) continue;
    out->cell_compartment[at] = room_of[i];
    queue.push_back(at);
  }
  while (!queue.empty()) {
    const size_t at = queue.front();
    queue.pop_front();
    const int x = int(at % size_t(grid.width)), y = int(at / size_t(grid.width));
    for (const auto& [dx, dy] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
      if (!grid.Inside(x + dx, y + dy) || grid.at(x + dx, y + dy) != DeckGrid::kFree) continue;
      const size_t j = size_t(y + dy) * size_t(grid.width) + size_t(x + dx);
      if (out->cell_compartment[j] != 0) continue;
      out->cell_compartment[j] = out->cell_compartment[at];
      queue.push_back(j);
    }
  }
  out->compartments.resize(room_id.size());
  for (uint32_t r = 0; r < out->compartments.size(); ++r) {
    out->compartments[r].id = r + 1;
    out->compartments[r].lo_m = Eigen::Vector2d::Constant(INFINITY);
    out->compartments[r].hi_m = Eigen::Vector2d::Constant(-INFINITY);
  }
  std::vector<uint64_t> cells(out->compartments.size(), 0);
  for (int y = 0; y < grid.height; ++y)
    for (int x = 0; x < grid.width; ++x) {
      const uint32_t r = out->cell_compartment[size_t(y) * size_t(grid.width) + size_t(x)];
      if (r == 0) continue;
      DeckCompartment& c = out->compartments[r - 1];
      const Eigen::Vector2d p = grid.Center(x, y);
      c.lo_m = c.lo_m.cwiseMin(p);
      c.hi_m = c.hi_m.cwiseMax(p);
      c.centroid_m += p;
      ++cells[r - 1];
    }
  for (size_t i = 0; i < n; ++i)
    if (room_of[i] != 0)
      out->compartments[room_of[i] - 1].max_clearance_m =
          std::max(out->compartments[room_of[i] - 1].max_clearance_m, s.nodes[i].clearance_m);
  for (size_t r = 0; r < out->compartments.size(); ++r) {
    DeckCompartment& c = out->compartments[r];
    c.area_m2 = double(cells[r]) * grid.cell_m * grid.cell_m;
    if (cells[r] > 0) c.centroid_m /= double(cells[r]);
  }
  return !room_id.empty();
}

}  // namespace

DeckCompartments FindCompartments(const DeckGrid& grid, const Skeleton& s,
                                  const CompartmentOptions& o) {
  DeckCompartments out;
  const size_t n = s.nodes.size();
  // Cores: the skeleton where it is wider than any opening.
  std::vector<uint32_t> parent(n);
  std::iota(parent.begin(), parent.end(), 0u);
  std::vector<uint8_t> wide(n);
  for (size_t i = 0; i < n; ++i)
    wide[i] = GapWidth(s, grid, s.nodes[i].clearance_m) >= o.max_opening_width_m;
  for (const SkeletonEdge& e : s.edges)
    if (wide[e.a] && wide[e.b] && GapWidth(s, grid, e.clearance_m) >= o.max_opening_width_m)
      parent[Find(parent, e.a)] = Find(parent, e.b);
  std::vector<double> core_widest(n, 0);
  for (size_t i = 0; i < n; ++i)
    if (wide[i])
      core_widest[Find(parent, uint32_t(i))] =
          std::max(core_widest[Find(parent, uint32_t(i))], s.nodes[i].clearance_m);
  // Rooms: cores that hold a disc of min_room_clearance_m, and then the
  // min_room_area_m2 of free space; the rest is narrow. Rooms too small are
  // banned and the rest found again.
  std::vector<uint8_t> banned(n, 0);
  for (int pass = 0;; ++pass) {
    out = DeckCompartments{};
    std::vector<uint32_t> root_of_room;
    if (!Solve(grid, s, o, parent, wide, core_widest, banned, &out, &root_of_room)) break;
    bool again = false;
    for (const DeckCompartment& c : out.compartments)
      if (c.area_m2 < o.min_room_area_m2) {
        banned[root_of_room[c.id - 1]] = 1;
        again = true;
      }
    if (!again || pass == 16) break;
  }
  return out;
}

}  // namespace hazmap::planning
