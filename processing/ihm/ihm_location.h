// An IHM item's location as written ("Engine room, tank top, Fr. 3-9, port")
// parsed into compartment, deck, frame range and side, and resolved to a place
// in the ship frame, with the reason when it cannot be; and the inverse: a
// point of the ship described the way an IHM would write it.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "processing/ihm/ship_frame.h"

namespace hazmap::ihm {

enum class ShipSide { kAny, kPort, kStarboard, kCentre };
const char* ShipSideName(ShipSide side);  // "", "port", "starboard", "centre"

struct LocationOptions {
  double centre_half_width_m = 1.0;  // "centre line" is |y| <= this
};

struct ParsedLocation {
  int compartment = -1;  // index into the compartments given, or -1
  int deck = -1;         // index into ShipFrame::decks(), or -1
  std::optional<double> frame_lo, frame_hi;
  ShipSide side = ShipSide::kAny;
  bool whole_ship = false;            // "throughout the ship", "whole vessel"
  std::vector<std::string> unparsed;  // words that named nothing
};

struct ResolvedLocation {
  ParsedLocation parsed;
  std::optional<ShipPlace> place;  // nullopt: unresolved, see reason
  // "compartment", "frames" (a deck and frames), "deck" or "ship": how narrow the place is.
  std::string precision;
  std::string reason;  // why there is no place; or, with a place, what was ignored
};

// Resolves `text` against the ship's decks and compartments.
ResolvedLocation ResolveLocation(std::string_view text, const ShipFrame& ship,
                                 const std::vector<ShipCompartment>& compartments,
                                 const LocationOptions& options = {});

// "Cabin P2, 2nd deck, Fr. 21, port" for a point in the ship frame.
std::string DescribeLocation(const Eigen::Vector3d& p_ship_m, const ShipFrame& ship,
                             const std::vector<ShipCompartment>& compartments,
                             const LocationOptions& options = {});

// Index of the compartment whose prism holds p, or -1.
int CompartmentAt(const Eigen::Vector3d& p_ship_m,
                  const std::vector<ShipCompartment>& compartments);

}  // namespace hazmap::ihm
