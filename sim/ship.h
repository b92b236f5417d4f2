// A procedural ship interior and the walk a surveyor takes through it.
#pragma once

#include <cstdint>
#include <vector>

#include "sim/scene.h"

namespace hazmap::sim {

struct ShipOptions {
  double length_m = 24.0;  // inside the end bulkheads
  double beam_m = 12.0;
  int decks = 2;  // >= 2; joined by stairs through deck hatches
  double deck_height_m = 3.0;
  double corridor_width_m = 1.6;
  double landing_length_m = 4.6;  // full-beam stair landings at each end of the corridor
};

// A point of the planned walk: where the feet are, how high the rig is carried
// above them, and the walking speed wanted there.
struct Waypoint {
  Eigen::Vector3d floor_m = Eigen::Vector3d::Zero();
  double rig_height_m = 1.4;
  double speed_mps = 0.45;
};

struct ShipLayout {
  Scene scene;  // built (Scene::Build called)
  // A tour through every compartment, starting in the engine room: corridors,
  // doors, the ballast tank's manhole, stairs up through each deck.
  std::vector<Waypoint> tour;
};

// Deterministic for (options, seed). Options too small for the layout are
// raised to decks >= 2, length >= 18 m, beam >= 8 m.
ShipLayout GenerateShip(const ShipOptions& options, uint64_t seed);

}  // namespace hazmap::sim
