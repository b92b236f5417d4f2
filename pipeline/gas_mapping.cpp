#include "pipeline/gas_mapping.h"

#include <nlohmann/json.hpp>

#include <fstream>
#include <sstream>

#include "processing/core/trajectory.h"
#include "storage/files.h"
#include "storage/gas_grid.h"

namespace hazmap::pipeline {
namespace {

using nlohmann::json;

json Vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

Eigen::Vector3d VecOf(const json& j) {
  return {j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()};
}

json HotspotJson(const gas::GasHotspot& h) {
  return {{"threshold", h.threshold},
          {"peak_value", h.peak_value},
          {"mean_value", h.mean_value},
          {"peak_cell_m", Vec(h.peak_cell_m)},
          {"source_m", Vec(h.source_m)},
          {"source_uncertainty_m", h.source_uncertainty_m},
          {"source_value", h.source_value},
          {"centroid_m", Vec(h.centroid_m)},
          {"lo_m", Vec(h.lo_m)},
          {"hi_m", Vec(h.hi_m)},
          {"volume_m3", h.volume_m3},
          {"cell_count", h.cell_count},
          {"readings", h.readings},
          {"confidence", h.confidence}};
}

gas::GasHotspot HotspotOf(const json& j, const std::string& species) {
  gas::GasHotspot h;
  h.species = species;
  h.threshold = j.at("threshold");
  h.peak_value = j.at("peak_value");
  h.mean_value = j.at("mean_value");
  h.peak_cell_m = VecOf(j.at("peak_cell_m"));
  h.source_m = VecOf(j.at("source_m"));
  h.source_uncertainty_m = j.at("source_uncertainty_m");
  h.source_value = j.at("source_value");
  h.centroid_m = VecOf(j.at("centroid_m"));
  h.lo_m = VecOf(j.at("lo_m"));
  h.hi_m = VecOf(j.at("hi_m"));
  h.volume_m3 = j.at("volume_m3");
  h.cell_count = j.at("cell_count");
  h.readings = j.at("readings").get<std::vector<uint32_t>>();
  h.confidence = j.at("confidence");
  return h;
}

}  // namespace

const SpeciesLayer* GasLayer::Find(const std::string& name) const {
  for (const SpeciesLayer& s : species)
    if (s.name == name || s.name.rfind(name + "_", 0) == 0) return &s;
  return nullptr;
}

Result<GasLayer> MapGas(const ingest::GasSession& gas, const std::vector<StampedPose>& trajectory,
                        const PointCloud* structure, const GasOptions& o,
                        const Interrupter& interrupter) {
  if (trajectory.empty()) return InvalidArgument("gas mapping needs a trajectory");
  GasLayer layer;
  layer.options = o;
  layer.t90_s = o.compensate_lag ? gas.calibration.t90_s : 0.0;
  layer.walls = gas::WallGrid(o.wall_voxel_m);
  if (structure) layer.walls.Insert(structure->xyz_m);
  const TrajectoryInterpolator traj(trajectory);
  const double t0 = trajectory.front().stamp_s - o.max_extrapolation_s,
               t1 = trajectory.back().stamp_s + o.max_extrapolation_s;
  std::vector<size_t> kept;
  for (size_t i = 0; i < gas.log.stamp_s.size(); ++i) {
    const double t = gas.log.stamp_s[i];
    if (t < t0 || t > t1) continue;
    kept.push_back(i);
    layer.stamp_s.push_back(t);
    layer.inlet_world_m.push_back(traj.At(t) * gas.calibration.inlet_lidar_m);
  }
  if (kept.empty())
    return InvalidArgument("gas.csv: no reading falls within the trajectory's time span");
  Interrupter kernel_progress = interrupter;
  kernel_progress.on_progress = [&](double f, std::string_view m) {
    interrupter.progress(0.8 * f, m);
  };
  HAZMAP_ASSIGN_OR_RETURN(
      gas::GasKernel kernel,
      gas::GasKernel::Build(layer.inlet_world_m, structure ? &layer.walls : nullptr, o.map,
                            kernel_progress));
  gas::LagOptions lag;
  lag.t90_s = layer.t90_s;
  lag.smoothing_sigma_s = o.lag_smoothing_sigma_s;
  for (const ingest::GasColumn& column : gas.log.columns) {
    if (!column.concentration) continue;
    if (interrupter.cancelled()) return Cancelled("gas mapping cancelled");
    SpeciesLayer s;
    s.name = column.name;
    s.unit = column.unit;
    for (size_t i : kept) s.raw.push_back(column.value[i]);
    double noise = gas::EstimateReadingNoise(s.raw);
    s.value = s.raw;
    if (layer.t90_s > 0) {
      gas::LagCompensated c = gas::CompensateLag(layer.stamp_s, s.raw, lag);
      s.value = std::move(c.value);
      noise *= c.noise_gain;
    }
    s.map = kernel.Map(s.name, s.value, noise);
    Result<std::vector<gas::GasHotspot>> hot = gas::FindHotspots(
        s.map, layer.inlet_world_m, s.value, structure ? &layer.walls : nullptr, o.hotspots);
    if (!hot.ok()) return hot.status();
    s.hotspots = std::move(hot).value();
    interrupter.progress(
        0.8 + 0.2 * double(layer.species.size() + 1) / double(gas.log.columns.size()),
        s.name + ": " + std::to_string(s.hotspots.size()) + " hotspots");
    layer.species.push_back(std::move(s));
  }
  return layer;
}

Status WriteGasLayer(const std::filesystem::path& map_dir, const GasLayer& layer) {
  std::vector<gas::GasMap> maps;
  json species = json::array();
  for (const SpeciesLayer& s : layer.species) {
    maps.push_back(s.map);
    json hot = json::array();
    for (const gas::GasHotspot& h : s.hotspots) hot.push_back(HotspotJson(h));
    species.push_back({{"name", s.name},
                       {"unit", s.unit},
                       {"background", s.map.background},
                       {"noise", s.map.noise},
                       {"cells", s.map.size()},
                       {"raw", s.raw},
                       {"value", s.value},
                       {"hotspots", hot}});
  }
  HAZMAP_RETURN_IF_ERROR(storage::WriteGasGrids(map_dir / kGasGrids, maps, layer.walls));
  json inlet = json::array();
  for (const Eigen::Vector3d& p : layer.inlet_world_m) inlet.push_back(Vec(p));
  const GasOptions& o = layer.options;
  const json manifest = {
      {"format", "hazmap-gas/1"},
      {"grids", kGasGrids},
      {"t90_s", layer.t90_s},
      {"options",
       {{"method", o.map.method == gas::GasMethod::kKernelDmv ? "kernel_dmv" : "seed_weights"},
        {"cell_m", o.map.cell_m},
        {"kernel_sigma_m", o.map.kernel_sigma_m},
        {"kernel_reach_sigmas", o.map.kernel_reach_sigmas},
        {"confidence_weight", o.map.confidence_weight},
        {"walls_block", o.map.walls_block},
        {"wall_voxel_m", o.wall_voxel_m},
        {"compensate_lag", o.compensate_lag},
        {"lag_smoothing_sigma_s", o.lag_smoothing_sigma_s},
        {"relative_threshold", o.hotspots.relative_threshold},
        {"min_excess", o.hotspots.min_excess},
        {"min_volume_m3", o.hotspots.min_volume_m3},
        {"fit_source", o.hotspots.fit_source},
        {"fit_radius_m", o.hotspots.fit_radius_m}}},
      {"readings", {{"stamp_s", layer.stamp_s}, {"inlet_world_m", inlet}}},
      {"species", species}};
  return storage::WriteFileAtomic(map_dir / kGasManifest, manifest.dump(1) + "\n");
}

Result<std::optional<GasLayer>> ReadGasLayer(const std::filesystem::path& map_dir) {
  std::error_code ec;
  if (!std::filesystem::exists(map_dir / kGasManifest, ec)) return std::optional<GasLayer>();
  std::ifstream in(map_dir / kGasManifest);
  std::stringstream text;
  text << in.rdbuf();
  HAZMAP_ASSIGN_OR_RETURN(storage::GasGrids grids, storage::ReadGasGrids(map_dir / kGasGrids));
  GasLayer layer;
  try {
    const json j = json::parse(text.str());
    layer.t90_s = j.at("t90_s");
    const json& o = j.at("options");
    layer.options.map.method =
        o.at("method") == "kernel_dmv" ? gas::GasMethod::kKernelDmv : gas::GasMethod::kSeedWeights;
    layer.options.map.cell_m = o.at("cell_m");
    layer.options.map.kernel_sigma_m = o.at("kernel_sigma_m");
    layer.options.map.kernel_reach_sigmas = o.at("kernel_reach_sigmas");
    layer.options.map.confidence_weight = o.at("confidence_weight");
    layer.options.map.walls_block = o.at("walls_block");
    layer.options.wall_voxel_m = o.at("wall_voxel_m");
    layer.options.compensate_lag = o.at("compensate_lag");
    layer.options.lag_smoothing_sigma_s = o.at("lag_smoothing_sigma_s");
    layer.options.hotspots.relative_threshold = o.at("relative_threshold");
    layer.options.hotspots.min_excess = o.at("min_excess");
    layer.options.hotspots.min_volume_m3 = o.at("min_volume_m3");
    layer.options.hotspots.fit_source = o.at("fit_source");
    layer.options.hotspots.fit_radius_m = o.at("fit_radius_m");
    layer.stamp_s = j.at("readings").at("stamp_s").get<std::vector<double>>();
    for (const json& p : j.at("readings").at("inlet_world_m"))
      layer.inlet_world_m.push_back(VecOf(p));
    for (const json& s : j.at("species")) {
      SpeciesLayer sp;
      sp.name = s.at("name");
      sp.unit = s.at("unit");
      sp.raw = s.at("raw").get<std::vector<double>>();
      sp.value = s.at("value").get<std::vector<double>>();
      for (const json& h : s.at("hotspots")) sp.hotspots.push_back(HotspotOf(h, sp.name));
      bool found = false;
      for (gas::GasMap& m : grids.maps)
        if (m.species == sp.name) sp.map = std::move(m), found = true;
      if (!found)
        return DataLoss((map_dir / kGasGrids).string() + ": no grids for species '" + sp.name +
                        "'");
      if (sp.value.size() != layer.stamp_s.size())
        return DataLoss((map_dir / kGasManifest).string() + ": species '" + sp.name + "' has " +
                        std::to_string(sp.value.size()) + " readings for " +
                        std::to_string(layer.stamp_s.size()) + " stamps");
      layer.species.push_back(std::move(sp));
    }
  } catch (const json::exception& e) {
    return DataLoss((map_dir / kGasManifest).string() + ": " + e.what());
  }
  layer.walls = std::move(grids.walls);
  return std::optional<GasLayer>(std::move(layer));
}

}  // namespace hazmap::pipeline
