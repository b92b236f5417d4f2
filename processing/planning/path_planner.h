// Safe paths on a deck: A* over the free-space skeleton restricted to edges
// with the required clearance, joined to the start and goal by straight
// clear segments, then shortened by string pulling against the deck's
// clearance map; the corners kept are the guiding points.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "processing/core/status.h"
#include "processing/planning/deck_slice.h"
#include "processing/planning/skeleton.h"

namespace hazmap::planning {

// Distance to the nearest non-free cell (structure or unknown) of a deck:
// per cell, the nearest such cell (a Euclidean feature transform); at a
// point, the distance to the nearest of those of its 3 x 3 cells, less half
// a cell diagonal (structure can lie anywhere in its cell).
struct ClearanceMap {
  const DeckGrid* grid = nullptr;
  std::vector<float> clearance_m;  // per cell, from its centre; < 0 off free space
  std::vector<int32_t> nearest;    // per cell: index of the nearest non-free cell
  double At(const Eigen::Vector2d& p_m) const;
  // Whether the segment keeps `clearance_m` everywhere (sampled every half cell).
  bool SegmentClear(const Eigen::Vector2d& a_m, const Eigen::Vector2d& b_m,
                    double clearance_m) const;
};

// By the exact Euclidean distance transform of Felzenszwalb and Huttenlocher.
ClearanceMap ComputeClearance(const DeckGrid& grid);

struct PathOptions {
  double clearance_m = 0.3;  // the machine's radius plus margin, kept everywhere on the path
  // Kept on top, for the map's own error (surface noise of ~1-2 cm, and
  // structure a few returns thin): the path keeps clearance_m from the real
  // structure, not only from the map's.
  double map_margin_m = 0.03;
  bool smooth = true;             // string pulling; false keeps the skeleton route
  double connect_radius_m = 6.0;  // start and goal join skeleton nodes this near
  int connect_candidates = 12;    // nearest nodes tried for each

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct PlannedPath {
  std::vector<Eigen::Vector2d> waypoints_m;  // start, guiding points, goal
  std::vector<Eigen::Vector2d> route_m;      // the skeleton route before smoothing
  double length_m = 0;
  double min_clearance_m = 0;  // the least on the path (clearance map), >= clearance + margin
  uint64_t nodes_expanded = 0;
};

// NOT_FOUND when the goal cannot be reached with the clearance (the message
// says which end is stuck); INVALID_ARGUMENT for ends off free space.
Result<PlannedPath> PlanPath(const DeckGrid& grid, const ClearanceMap& clearance,
                             const Skeleton& skeleton, const Eigen::Vector2d& start_m,
                             const Eigen::Vector2d& goal_m, const PathOptions& options);

// A deck for planning across decks: its grid, clearance map and skeleton.
struct PlanningDeck {
  const DeckGrid* grid = nullptr;
  const ClearanceMap* clearance = nullptr;
  const Skeleton* skeleton = nullptr;
};

struct MultiDeckPath {
  // Start on the first deck, the climb the walk made, goal on the second;
  // deck parts at the middle of their slice.
  std::vector<Eigen::Vector3d> waypoints_m;
  double length_m = 0;
  double climb_length_m = 0;  // along the walk between the decks
  PlannedPath from_deck, to_deck;
};

// Where the map connects two decks, the walk went from one to the other
// (stairs, a hatch): the path plans to where it left the first deck's band,
// follows the walk up or down, and plans on from where it reached the
// second. The shortest over the walk's crossings; the climb itself keeps the
// clearance the walk had. NOT_FOUND when the walk never went between them
// or no crossing is reachable with the clearance.
Result<MultiDeckPath> PlanAcrossDecks(const PlanningDeck& from, const PlanningDeck& to,
                                      const std::vector<StampedPose>& walk,
                                      const Eigen::Vector2d& start_m, const Eigen::Vector2d& goal_m,
                                      const PathOptions& options);

}  // namespace hazmap::planning
