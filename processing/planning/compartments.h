// Compartments of a deck and the narrow openings between them, from its
// skeleton: where the skeleton is wide (clearance of half the widest opening
// or more) it runs through a room; a stretch narrower than that which joins
// two such rooms passes an opening (a door, a manhole), found at its narrowest.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "processing/core/status.h"
#include "processing/planning/deck_slice.h"
#include "processing/planning/skeleton.h"

namespace hazmap::planning {

struct CompartmentOptions {
  // Gaps narrower than this between two rooms are openings (doors ~0.8 m,
  // manholes ~0.6 m); wider ones (a corridor entering a landing) join rooms.
  double max_opening_width_m = 1.1;
  // A compartment holds a free disc of at least this radius; narrower
  // pockets belong to the room they open into.
  double min_room_clearance_m = 0.65;
  // Smaller rooms (recesses behind machinery, unseen box interiors) belong
  // to their neighbours.
  double min_room_area_m2 = 3.0;
};

struct DeckCompartment {
  uint32_t id = 0;  // 1.. on the deck
  double area_m2 = 0;
  Eigen::Vector2d lo_m = Eigen::Vector2d::Zero(), hi_m = Eigen::Vector2d::Zero();
  Eigen::Vector2d centroid_m = Eigen::Vector2d::Zero();
  double max_clearance_m = 0;
};

struct DeckOpening {
  uint32_t id = 0;                                 // 1.. on the deck
  Eigen::Vector2d xy_m = Eigen::Vector2d::Zero();  // the narrowest point
  double width_m = 0;                              // estimated clear width there
  uint32_t from = 0, to = 0;                       // compartment ids, from < to
};

struct DeckCompartments {
  std::vector<DeckCompartment> compartments;
  std::vector<DeckOpening> openings;
  std::vector<uint32_t> cell_compartment;  // per grid cell: compartment id, 0 = none
};

DeckCompartments FindCompartments(const DeckGrid& grid, const Skeleton& skeleton,
                                  const CompartmentOptions& options);

}  // namespace hazmap::planning
