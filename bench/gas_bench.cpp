#include "bench/gas_bench.h"

#include "eval/evaluate.h"
#include "ingest/session.h"
#include "pipeline/gas_mapping.h"
#include "pipeline/process_session.h"
#include "sim/truth.h"
#include "storage/point_grid.h"

namespace hazmap::bench {
namespace {

using nlohmann::json;

struct Method {
  const char* name;
  pipeline::GasOptions options;
  bool walls;
};

std::vector<Method> Methods() {
  pipeline::GasOptions ours;
  pipeline::GasOptions no_lag = ours;
  no_lag.compensate_lag = false;
  pipeline::GasOptions peak_cell = ours;
  peak_cell.hotspots.fit_source = false;
  // Seed 1: readings above background add to the voxels around the pose;
  // the hottest voxel is the source. No lag compensation, no walls.
  pipeline::GasOptions seed;
  seed.compensate_lag = false;
  seed.map.method = gas::GasMethod::kSeedWeights;
  seed.hotspots.fit_source = false;
  return {{"ours", ours, true},
          {"ours_no_walls", ours, false},
          {"ours_no_lag", no_lag, true},
          {"ours_hottest_cell", peak_cell, true},
          {"seed", seed, false}};
}

}  // namespace

Result<json> RunGasBench(const GasBenchOptions& o, const Progress& say) {
  if (o.sessions.size() != o.maps.size() || o.sessions.empty())
    return InvalidArgument("gas bench: give as many --map as --session (at least one)");
  const std::vector<Method> methods = Methods();
  json per_session = json::array();
  std::map<std::string, std::vector<double>> errors, seconds;
  std::map<std::string, int> right, sources, false_hot, hotspots;
  for (size_t k = 0; k < o.sessions.size(); ++k) {
    say("session " + o.sessions[k].string());
    Result<std::optional<ingest::GasSession>> gas = ingest::ReadGasSession(o.sessions[k]);
    if (!gas.ok()) return gas.status();
    if (!*gas) return InvalidArgument(o.sessions[k].string() + ": no gas.csv");
    Result<std::vector<StampedPose>> traj =
        ingest::ReadTumTrajectory(o.maps[k] / pipeline::kRefinedTrajectory);
    if (!traj.ok()) return traj.status();
    Result<std::shared_ptr<const storage::PointGrid>> grid =
        storage::PointGrid::Open(o.maps[k] / pipeline::kPointsGrid);
    if (!grid.ok()) return grid.status();
    PointCloud structure;
    structure.xyz_m = (*grid)->ReadAll().xyz_m;
    std::optional<sim::Truth> truth;
    if (o.score) {
      Result<sim::Truth> t = sim::LoadTruth(o.sessions[k]);
      if (!t.ok()) return t.status();
      truth = std::move(t).value();
    }
    json s = {{"session", o.sessions[k].string()},
              {"readings", (*gas)->log.stamp_s.size()},
              {"map_points", structure.size()}};
    if (truth) {
      json src = json::array();
      for (const sim::GasSource& g : truth->gas.sources)
        src.push_back({{"species", g.species},
                       {"position_m", {g.position_m.x(), g.position_m.y(), g.position_m.z()}},
                       {"peak_ppm", g.peak_ppm},
                       {"compartment", truth->scene.compartments[size_t(g.compartment)].name}});
      s["sources"] = src;
    }
    for (const Method& m : methods) {
      const Clock::time_point t0 = Clock::now();
      Result<pipeline::GasLayer> layer =
          pipeline::MapGas(**gas, *traj, m.walls ? &structure : nullptr, m.options, {});
      if (!layer.ok()) return layer.status();
      const double secs = Seconds(t0);
      seconds[m.name].push_back(secs);
      std::vector<eval::GasDetection> found;
      json hot = json::array();
      for (const pipeline::SpeciesLayer& sp : layer->species) {
        // The ship-mapping paper's map has no scale to threshold against: its hot region is
        // within half of its maximum.
        std::vector<gas::GasHotspot> spots = sp.hotspots;
        if (m.options.map.method == gas::GasMethod::kSeedWeights) {
          float top = 0;
          for (float v : sp.map.mean) top = std::max(top, v);
          gas::HotspotOptions h = m.options.hotspots;
          h.threshold = 0.5 * top;
          h.min_confidence = 0;
          Result<std::vector<gas::GasHotspot>> r =
              top > 0 ? gas::FindHotspots(sp.map, layer->inlet_world_m, sp.value, nullptr, h)
                      : Result<std::vector<gas::GasHotspot>>(std::vector<gas::GasHotspot>{});
          if (!r.ok()) return r.status();
          spots = std::move(r).value();
        }
        for (const gas::GasHotspot& h : spots) {
          found.push_back({sp.name, h.source_m});
          hot.push_back({{"species", sp.name},
                         {"source_m", {h.source_m.x(), h.source_m.y(), h.source_m.z()}},
                         {"uncertainty_m", h.source_uncertainty_m},
                         {"peak_value", h.peak_value},
                         {"confidence", h.confidence}});
        }
      }
      json r = {{"seconds", secs}, {"hotspots", hot}};
      if (truth) {
        const eval::GasScore g = eval::ScoreGas(truth->scene, truth->gas, found);
        r["source_error_m"] = g.source_error_m;
        r["false_hotspots"] = g.false_detections;
        for (size_t i = 0; i < g.source_error_m.size(); ++i) {
          errors[m.name].push_back(std::min(g.source_error_m[i], 1e9));
          right[m.name] += g.right_compartment[i] ? 1 : 0;
          ++sources[m.name];
        }
        false_hot[m.name] += g.false_detections;
        hotspots[m.name] += g.detections;
      }
      s[m.name] = r;
    }
    per_session.push_back(s);
  }
  json summary = json::object();
  for (const Method& m : methods) {
    json x = {{"median_seconds", Median(seconds[m.name])}};
    if (o.score) {
      x["median_source_error_m"] = Median(errors[m.name]);
      x["p90_source_error_m"] = Quantile(errors[m.name], 0.9);
      x["right_compartment"] = double(right[m.name]) / double(std::max(1, sources[m.name]));
      x["false_hotspots_per_10_sessions"] = 10.0 * false_hot[m.name] / double(o.sessions.size());
      x["hotspots"] = hotspots[m.name];
      x["sources"] = sources[m.name];
    }
    summary[m.name] = x;
  }
  return json{{"sessions", per_session}, {"summary", summary}};
}

}  // namespace hazmap::bench
