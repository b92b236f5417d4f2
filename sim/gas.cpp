#include "sim/gas.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "sim/rng.h"

namespace hazmap::sim {

double GasField::Concentration(const Scene& scene, const std::string& species,
                               const Eigen::Vector3d& p, double t_s) const {
  double c = 0;
  for (const auto& [name, level] : background_ppm)
    if (name == species) c = level;
  const int here = scene.CompartmentAt(p);
  for (const GasSource& s : sources) {
    if (s.species != species) continue;
    double d = -1, factor = 1.0;
    if (here == s.compartment || here < 0) {
      d = (p - s.position_m).norm();
      if (here < 0) factor = 0.5 * (1.0 + leak_factor);  // in a doorway
    } else {
      for (const Opening& o : scene.openings) {
        if (!((o.from == here && o.to == s.compartment) ||
              (o.to == here && o.from == s.compartment)))
          continue;
        const double via = (p - o.center_m).norm() + (o.center_m - s.position_m).norm();
        if (d < 0 || via < d) d = via;
        factor = leak_factor;
      }
    }
    if (d < 0) continue;
    const double wave = 1.0 + fluctuation * std::sin(2.0 * M_PI * t_s / 37.0 + s.phase_rad);
    c += s.peak_ppm * factor * wave * std::exp(-d * d / (2.0 * s.length_m * s.length_m));
  }
  return c;
}

GasField PlaceGasSources(const Scene& scene, const Walk& walk, int count, uint64_t seed) {
  Rng rng = Rng::For(seed, 8);
  std::set<int> visited;
  for (double t = walk.start_s(); t <= walk.end_s(); t += 0.5) {
    const int c = scene.CompartmentAt(walk.PoseAt(t).translation());
    if (c >= 0 && scene.compartments[c].kind != "corridor" &&
        scene.compartments[c].kind != "landing")
      visited.insert(c);
  }
  if (visited.empty())  // a walk that never leaves a corridor: use where it is
    for (double t = walk.start_s(); t <= walk.end_s(); t += 0.5)
      if (int c = scene.CompartmentAt(walk.PoseAt(t).translation()); c >= 0) visited.insert(c);
  GasField field;
  const std::vector<int> rooms(visited.begin(), visited.end());
  for (int i = 0; i < count && !rooms.empty(); ++i) {
    GasSource s;
    s.compartment = rooms[rng.Index(rooms.size())];
    const Compartment& c = scene.compartments[s.compartment];
    s.species = rng.Chance(0.5) ? "CH4" : "H2";
    s.position_m = {rng.Uniform(c.lo_m.x() + 0.5, c.hi_m.x() - 0.5),
                    rng.Uniform(c.lo_m.y() + 0.5, c.hi_m.y() - 0.5),
                    c.lo_m.z() + rng.Uniform(0.3, 1.5)};
    s.peak_ppm = rng.Uniform(50.0, 500.0);
    const Eigen::Vector3d size = c.hi_m - c.lo_m;
    s.length_m = std::clamp(0.3 * std::min(size.x(), size.y()), 1.0, 3.0);
    s.phase_rad = rng.Uniform(0.0, 2.0 * M_PI);
    field.sources.push_back(s);
  }
  return field;
}

}  // namespace hazmap::sim
