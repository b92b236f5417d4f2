// `hazmap eval`: scores a processed map (and the session it came from)
// against the simulator's ground truth. Every metric is either a number or
// "not available" with the reason, never a guess.
#pragma once

#include <array>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"
#include "sim/gas.h"
#include "sim/scene.h"

namespace hazmap::eval {

struct EvalOptions {
  double completeness_radius_m = 0.02;     // a true surface sample is covered within this
  double surface_cap_m = 1.0;              // surface distances are capped here
  uint64_t max_scored_points = 2'000'000;  // surface error on an even subsample beyond this
  // Fused labels and colours are scored on the points an image saw within
  // this of a true surface (the same subsample).
  double fused_surface_tolerance_m = 0.05;
};

// A located gas source: a hotspot's species (gas.csv column, e.g. "CH4_ppm")
// and where it puts the source.
struct GasDetection {
  std::string species;
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
};

struct GasScore {
  // Per true source: distance to the nearest detection of its species
  // (+inf: none), and whether that detection lies in the source's compartment.
  std::vector<double> source_error_m;
  std::vector<bool> right_compartment;
  int detections = 0;
  // Detections in a compartment with no source of their species and further
  // than false_radius_m from every such source (leaked gas counts as false).
  int false_detections = 0;
};
GasScore ScoreGas(const sim::Scene& scene, const sim::GasField& field,
                  const std::vector<GasDetection>& detections, double false_radius_m = 3.0);

// The products of one processed session, however they were obtained.
struct MapProducts {
  std::vector<Eigen::Vector3f> points_m;      // the map's points, world frame
  bool denoised = false;                      // points_m went through denoising
  std::vector<Eigen::Vector3f> raw_points_m;  // the accumulated points before it, if kept
  // One per point of points_m where the map has them, else empty: unit
  // normals, the fused colour ({0, 0, 0}: no image saw the point) and the
  // fused class id (0: none).
  std::vector<Eigen::Vector3f> normal;
  std::vector<std::array<uint8_t, 3>> rgb;
  std::vector<uint16_t> label;
  std::optional<std::vector<StampedPose>> refined_trajectory;
  std::vector<std::string> stages;                        // processing stages the map went through
  std::optional<std::vector<GasDetection>> gas_hotspots;  // from gas.json, if mapped
};

// Reads a map directory written by `hazmap process` (points.vdb, map.json,
// trajectory_refined.txt when present).
Result<MapProducts> LoadMapDir(const std::filesystem::path& map_dir);

// Scores `map` against DIR/truth of the simulated session DIR (which also
// supplies the session's own trajectory and label masks).
Result<nlohmann::json> Evaluate(const std::filesystem::path& session_dir, const MapProducts& map,
                                const EvalOptions& options = {});

}  // namespace hazmap::eval
