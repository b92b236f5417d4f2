#include "processing/planning/skeleton.h"

#include <chrono>
#include <cmath>
#include <numeric>

#include "processing/spatial/delaunay.h"

namespace hazmap::planning {
namespace {

uint32_t Find(std::vector<uint32_t>& parent, uint32_t i) {
  while (parent[i] != i) i = parent[i] = parent[parent[i]];
  return i;
}

}  // namespace

std::vector<std::vector<std::pair<uint32_t, uint32_t>>> SkeletonAdjacency(const Skeleton& s) {
  std::vector<std::vector<std::pair<uint32_t, uint32_t>>> adj(s.nodes.size());
  for (uint32_t e = 0; e < s.edges.size(); ++e) {
    adj[s.edges[e].a].emplace_back(s.edges[e].b, e);
    adj[s.edges[e].b].emplace_back(s.edges[e].a, e);
  }
  return adj;
}

Status SkeletonOptions::Validate() const {
  const SkeletonOptions& o = *this;
  if (!(o.clearance_m >= 0) || !(o.spur_factor >= 0))
    return InvalidArgument("skeleton: clearance_m and spur_factor must be >= 0");
  return Status::Ok();
}

Result<Skeleton> BuildSkeleton(const DeckGrid& grid, const SkeletonOptions& o,
                               const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  Skeleton out;
  out.site_correction_m = 0.5 * std::sqrt(2.0) * grid.cell_m;
  // Sites: structure, and unknown cells that border free space.
  std::vector<Eigen::Vector2d> sites;
  for (int y = 0; y < grid.height; ++y)
    for (int x = 0; x < grid.width; ++x) {
      const uint8_t c = grid.at(x, y);
      bool site = c == DeckGrid::kOccupied;
      if (c == DeckGrid::kUnknown)
        for (const auto& [dx, dy] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}})
          site =
              site || (grid.Inside(x + dx, y + dy) && grid.at(x + dx, y + dy) == DeckGrid::kFree);
      if (site) sites.push_back(grid.Center(x, y));
    }
  out.sites = sites.size();
  spatial::DelaunayOptions dopt;
  dopt.resolution = grid.cell_m / 16;  // cell centres fall on the grid exactly
  const auto t0 = std::chrono::steady_clock::now();
  Result<spatial::Triangulation> dt = spatial::Delaunay(sites, dopt, interrupter);
  out.delaunay_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!dt.ok())
    return dt.status().code() == StatusCode::kCancelled
               ? dt.status()
               : InvalidArgument("skeleton: the deck has too little structure to triangulate (" +
                                 dt.status().message() + ")");
  out.triangles = dt->triangles.size();

  // Voronoi vertices: circumcentres in free space with enough clearance.
  const double corr = out.site_correction_m;
  std::vector<int64_t> node_of(dt->triangles.size(), -1);
  for (size_t t = 0; t < dt->triangles.size(); ++t) {
    const Eigen::Vector2d a = dt->points[dt->triangles[t][0]];
    const Eigen::Vector2d b = dt->points[dt->triangles[t][1]] - a;
    const Eigen::Vector2d c = dt->points[dt->triangles[t][2]] - a;
    const double d = 2 * (b.x() * c.y() - b.y() * c.x());
    const Eigen::Vector2d u((c.y() * b.squaredNorm() - b.y() * c.squaredNorm()) / d,
                            (b.x() * c.squaredNorm() - c.x() * b.squaredNorm()) / d);
    const double clearance = u.norm() - corr;
    const Eigen::Vector2d centre = a + u;
    if (clearance < o.clearance_m || grid.StateAt(centre) != DeckGrid::kFree) continue;
    node_of[t] = int64_t(out.nodes.size());
    out.nodes.push_back({centre, clearance});
  }
  if (out.nodes.empty())
    return InvalidArgument("skeleton: no free space with " + std::to_string(o.clearance_m) +
                           " m clearance on this deck");
  // Voronoi edges between kept vertices whose least clearance is enough; it
  // is reached where the edge comes nearest the middle of its Delaunay edge.
  std::vector<uint32_t> parent(out.nodes.size());
  std::iota(parent.begin(), parent.end(), 0u);
  std::vector<SkeletonEdge> edges;
  for (size_t t = 0; t < dt->triangles.size(); ++t) {
    if (node_of[t] < 0) continue;
    for (int e = 0; e < 3; ++e) {
      const int32_t nb = dt->neighbours[t][e];
      if (nb <= int32_t(t) || node_of[size_t(nb)] < 0) continue;
      const uint32_t na = uint32_t(node_of[t]), nn = uint32_t(node_of[size_t(nb)]);
      const Eigen::Vector2d p = out.nodes[na].xy_m, q = out.nodes[nn].xy_m;
      const Eigen::Vector2d s0 = dt->points[dt->triangles[t][(e + 1) % 3]],
                            s1 = dt->points[dt->triangles[t][(e + 2) % 3]];
      const Eigen::Vector2d mid = 0.5 * (s0 + s1);
      const double len = (q - p).norm();
      const double along = len > 0 ? std::clamp((mid - p).dot(q - p) / (len * len), 0.0, 1.0) : 0.0;
      const Eigen::Vector2d narrowest = p + along * (q - p);
      const double clearance =
          std::sqrt((narrowest - mid).squaredNorm() + 0.25 * (s1 - s0).squaredNorm()) - corr;
      if (clearance < o.clearance_m) continue;
      if (len < 1e-9) {  // cocircular sites: one Voronoi vertex, several triangles
        parent[Find(parent, na)] = Find(parent, nn);
        continue;
      }
      edges.push_back({na, nn, len, clearance, narrowest});
    }
  }
  // Merge coincident vertices, drop the edges that became loops or repeats.
  std::vector<int64_t> merged(out.nodes.size(), -1);
  std::vector<SkeletonNode> nodes;
  for (uint32_t i = 0; i < out.nodes.size(); ++i) {
    const uint32_t r = Find(parent, i);
    if (merged[r] < 0) {
      merged[r] = int64_t(nodes.size());
      nodes.push_back(out.nodes[r]);
    }
  }
  for (SkeletonEdge& e : edges) {
    e.a = uint32_t(merged[Find(parent, e.a)]);
    e.b = uint32_t(merged[Find(parent, e.b)]);
    if (e.a > e.b) std::swap(e.a, e.b);
  }
  std::sort(edges.begin(), edges.end(), [](const SkeletonEdge& x, const SkeletonEdge& y) {
    return std::pair(x.a, x.b) < std::pair(y.a, y.b);
  });
  out.nodes = std::move(nodes);
  out.edges.clear();
  for (const SkeletonEdge& e : edges)
    if (e.a != e.b && (out.edges.empty() || out.edges.back().a != e.a || out.edges.back().b != e.b))
      out.edges.push_back(e);

  // Spurs: leaf chains short against, and never wider than, their junction.
  const auto adj = SkeletonAdjacency(out);
  std::vector<uint8_t> drop(out.edges.size(), 0);
  for (uint32_t leaf = 0; leaf < out.nodes.size(); ++leaf) {
    if (adj[leaf].size() != 1) continue;
    std::vector<uint32_t> chain;
    double length = 0, widest = 0;
    uint32_t prev = leaf, at = leaf;
    while (true) {
      widest = std::max(widest, out.nodes[at].clearance_m);
      const auto& next = adj[at].size() == 1 || adj[at][0].first != prev ? adj[at][0] : adj[at][1];
      chain.push_back(next.second);
      length += out.edges[next.second].length_m;
      prev = at;
      at = next.first;
      if (adj[at].size() != 2) break;
    }
    if (adj[at].size() < 3) continue;  // an isolated chain, not a spur
    const double junction = out.nodes[at].clearance_m;
    if (length < o.spur_factor * junction && widest <= junction)
      for (uint32_t e : chain) drop[e] = 1;
  }
  std::vector<SkeletonEdge> kept;
  for (uint32_t e = 0; e < out.edges.size(); ++e)
    if (drop[e])
      ++out.pruned_edges;
    else
      kept.push_back(out.edges[e]);
  // Nodes left without edges go too.
  std::vector<int64_t> renum(out.nodes.size(), -1);
  std::vector<SkeletonNode> used;
  for (SkeletonEdge& e : kept)
    for (uint32_t* v : {&e.a, &e.b}) {
      if (renum[*v] < 0) {
        renum[*v] = int64_t(used.size());
        used.push_back(out.nodes[*v]);
      }
      *v = uint32_t(renum[*v]);
    }
  out.nodes = std::move(used);
  out.edges = std::move(kept);
  return out;
}

}  // namespace hazmap::planning
