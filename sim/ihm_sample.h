// A sample IHM for a simulated ship, in the form a real one takes: the ship's
// definition as its drawings would give it (ihm/ship.json: frame spacing,
// decks, compartments, reference marks, in the ship frame) and the inventory
// (ihm/ihm.csv: one row per item, the columns of the IMO guidelines), written
// from the scene. Like a real IHM it is imperfect, on purpose and on record
// (truth/ihm.json): one observed hazard group is left out, two items list
// hazards that are not there, and three locations cannot be placed.
#pragma once

#include <filesystem>

#include "ingest/session.h"
#include "processing/core/status.h"
#include "sim/truth.h"

namespace hazmap::sim {

inline constexpr const char* kIhmDir = ingest::kShipDocumentsDirName;
// The simulated ship's frame: x_ship = x_world + kAftPerpendicularX_m (the aft
// perpendicular 3 m aft of the engine room's aft bulkhead), y unchanged (port
// is +y), z_ship = z_world + kDoubleBottom_m (tank top above the baseline).
inline constexpr double kAftPerpendicularX_m = 3.0;
inline constexpr double kDoubleBottom_m = 1.2;
Eigen::Vector3d WorldToShip(const Eigen::Vector3d& p_world_m);

// Writes DIR/ihm/ship.json, DIR/ihm/ihm.csv and DIR/truth/ihm.json from the
// truth of the simulated session DIR.
Status WriteSampleIhm(const Truth& truth, const std::filesystem::path& dir);

}  // namespace hazmap::sim
