// The free-space skeleton of a deck (the unloader paper's Voronoi skeleton):
// structure cells and the border of unknown space are Delaunay sites; the
// Voronoi vertices (circumcentres) in free space and the Voronoi edges
// between them with enough clearance form a graph along the middle of the
// free space; short spurs into corners are pruned.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <utility>
#include <vector>

#include "processing/core/status.h"
#include "processing/planning/deck_slice.h"

namespace hazmap::planning {

struct SkeletonOptions {
  // Voronoi edges closer than this to structure are dropped. Openings
  // narrower than twice it disappear from the graph, so it is small (a
  // manhole is 0.6 m); a planner asks for its machine's clearance on top.
  double clearance_m = 0.15;
  // A leaf branch is a spur (pruned) when it is shorter than spur_factor x the
  // clearance where it joins the graph and never wider than there.
  double spur_factor = 1.5;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct SkeletonNode {
  Eigen::Vector2d xy_m = Eigen::Vector2d::Zero();
  double clearance_m = 0;  // distance to the nearest structure, conservatively
};

struct SkeletonEdge {
  uint32_t a = 0, b = 0;
  double length_m = 0;
  double clearance_m = 0;                                 // the least along the edge
  Eigen::Vector2d narrowest_m = Eigen::Vector2d::Zero();  // where it is least
};

struct Skeleton {
  std::vector<SkeletonNode> nodes;
  std::vector<SkeletonEdge> edges;
  // Clearances are distances to site cell centres minus this (half a cell
  // diagonal), so they never overstate the distance to structure.
  double site_correction_m = 0;
  uint64_t sites = 0, triangles = 0, pruned_edges = 0;
  double delaunay_s = 0;
};

// Neighbours of every node: (node, edge) pairs.
std::vector<std::vector<std::pair<uint32_t, uint32_t>>> SkeletonAdjacency(const Skeleton& s);

// INVALID_ARGUMENT for bad options or a grid with no free space.
Result<Skeleton> BuildSkeleton(const DeckGrid& grid, const SkeletonOptions& options,
                               const Interrupter& interrupter);

}  // namespace hazmap::planning
