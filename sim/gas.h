// Gas sources and the plume they keep inside their compartments.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "sim/scene.h"
#include "sim/walk.h"

namespace hazmap::sim {

struct GasSource {
  std::string species;  // "CH4" or "H2"
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
  double peak_ppm = 100.0;  // above background, at the source
  double length_m = 2.0;    // Gaussian spread of the plume
  int compartment = -1;
  double phase_rad = 0.0;  // of the slow fluctuation
};

struct GasField {
  std::vector<GasSource> sources;
  // Species and their background level, ppm (the session's gas columns).
  std::vector<std::pair<std::string, double>> background_ppm = {{"CH4", 1.9}, {"H2", 0.5}};
  double leak_factor = 0.25;  // share that passes an opening into the next compartment
  double fluctuation = 0.15;  // relative amplitude of the slow (37 s) fluctuation

  // True concentration at p and time t, ppm. Gas does not pass a bulkhead: only
  // the source's compartment and, through their openings, its neighbours see it.
  double Concentration(const Scene& scene, const std::string& species, const Eigen::Vector3d& p,
                       double t_s) const;
};

// `count` sources of random species in compartments the walk passes through.
GasField PlaceGasSources(const Scene& scene, const Walk& walk, int count, uint64_t seed);

}  // namespace hazmap::sim
