#include "processing/ihm/linking.h"

#include <algorithm>
#include <cmath>

namespace hazmap::ihm {
namespace {

// How far above a compartment's deckhead its fittings may reach: the deck
// plating they are mounted on.
constexpr double kDeckPlating_m = 0.05;

}  // namespace

const char* ObservationKindName(ObservationKind kind) {
  return kind == ObservationKind::kInstance ? "instance" : "hotspot";
}

int AssignCompartment(const Eigen::Vector3d& p, const std::vector<ShipCompartment>& cs,
                      double margin_m) {
  const int inside = CompartmentAt(p, cs);
  if (inside >= 0) return inside;
  int best = -1;
  double best_d = margin_m;
  for (size_t k = 0; k < cs.size(); ++k) {
    if (p.z() < cs[k].z_lo_m || p.z() > cs[k].z_hi_m + kDeckPlating_m) continue;
    const double d = OutlineDistance(cs[k].xy_m, p.head<2>());
    if (d <= best_d) {
      best = int(k);
      best_d = d;
    }
  }
  return best;
}

AxisAlignedBox TransformBox(const Eigen::Isometry3d& T, const AxisAlignedBox& b) {
  AxisAlignedBox out{Eigen::Vector3d::Constant(INFINITY), Eigen::Vector3d::Constant(-INFINITY)};
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector3d c((k & 1) ? b.max_m.x() : b.min_m.x(),
                            (k & 2) ? b.max_m.y() : b.min_m.y(),
                            (k & 4) ? b.max_m.z() : b.min_m.z());
    const Eigen::Vector3d p = T * c;
    out.min_m = out.min_m.cwiseMin(p);
    out.max_m = out.max_m.cwiseMax(p);
  }
  return out;
}

bool RuleMatches(const HazardMaterial& m, const ResolvedLocation& loc, const Observation& o,
                 const LinkRuleOptions& options) {
  if (!loc.place) return false;
  if (o.is_instance()) {
    if (o.points < options.min_instance_points) return false;  // label noise
    if (std::find(m.suspect_classes.begin(), m.suspect_classes.end(), o.class_name) ==
        m.suspect_classes.end())
      return false;
    const bool in_compartment =
        loc.parsed.compartment < 0 || o.compartment == loc.parsed.compartment;
    return in_compartment &&
           loc.place->Contains(o.position_ship_m, options.margin_m, kDeckPlating_m);
  }
  // Sessions name gas columns with their unit ("CH4_ppm"); the rules name the gas.
  const std::string gas = o.species.substr(0, o.species.find('_'));
  if (std::find(m.gas_species.begin(), m.gas_species.end(), gas) == m.gas_species.end())
    return false;
  return loc.place->Contains(o.position_ship_m, options.gas_margin_m, kDeckPlating_m);
}

std::string RuleName(const HazardMaterial& m, const Observation& o) {
  return m.key + "~" + (o.is_instance() ? o.class_name : o.species);
}

}  // namespace hazmap::ihm
