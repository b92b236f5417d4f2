// What the scans observed, in the ship frame, and the rules that link an IHM
// item to the observations in its place: a material's suspect surface classes
// (asbestos <-> insulation and gaskets, PCB <-> cables and panels, ...) and
// its gases (oily sludge <-> CH4).
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "processing/core/region.h"
#include "processing/fusion/label_map.h"
#include "processing/ihm/hazard_materials.h"
#include "processing/ihm/ihm_location.h"
#include "processing/ihm/ship_frame.h"

namespace hazmap::ihm {

enum class ObservationKind { kInstance, kHotspot };
// "instance" | "hotspot", as links and the API name them.
const char* ObservationKindName(ObservationKind kind);

// Something a scan saw, in the ship frame.
struct Observation {
  ObservationKind kind = ObservationKind::kInstance;
  std::string session_id;
  uint32_t instance = 0;  // instance
  std::string class_name;
  uint64_t points = 0;
  float confidence = 0;
  std::string species;  // hotspot
  uint32_t rank = 0;    // hotspot: hottest first within its species
  double peak_value = 0;
  Eigen::Vector3d position_ship_m = Eigen::Vector3d::Zero();  // centroid, or the gas source
  AxisAlignedBox bounds_ship_m{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  int compartment = -1;                       // into the ship's compartments
  std::string where;                          // as an IHM would write it
  std::vector<fusion::ImageEvidence> images;  // best first

  bool is_instance() const { return kind == ObservationKind::kInstance; }
  // The link target: the instance's id, or the hotspot's rank.
  int64_t target() const { return is_instance() ? int64_t(instance) : int64_t(rank); }
};

// How far a place reaches for an observation to be in it.
struct LinkRuleOptions {
  double margin_m = 0.15;             // instances this near an item's place are in it
  double gas_margin_m = 0.5;          // the same for gas sources (their fit is looser)
  uint64_t min_instance_points = 30;  // smaller instances are label noise to the rules
};

// The compartment holding p, or the nearest across within margin_m (walls
// are thin; a fitting's centroid can sit in the bulkhead it is mounted on).
// In z it may reach the deck plating above the deckhead, never below the
// floor: what hangs under a deck belongs to the space below. -1: none.
int AssignCompartment(const Eigen::Vector3d& p, const std::vector<ShipCompartment>& compartments,
                      double margin_m);

// The axis-aligned bounds of `box` moved by T.
AxisAlignedBox TransformBox(const Eigen::Isometry3d& T, const AxisAlignedBox& box);

// Whether `o` falls in the item's place by its material's rules: a suspect
// class within the place, or a source of one of its gases near it.
bool RuleMatches(const HazardMaterial& material, const ResolvedLocation& location,
                 const Observation& o, const LinkRuleOptions& options = {});

// The rule's name as links record it: "asbestos~insulation", "oily_sludge~CH4_ppm".
std::string RuleName(const HazardMaterial& material, const Observation& o);

}  // namespace hazmap::ihm
