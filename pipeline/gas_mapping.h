// A session's gas layer: the readings placed at the sensor inlet along the
// trajectory, lag-compensated, mapped per species (processing/gas/gas_map.h),
// their hotspots, and the files that keep them beside the map (gas.vdb,
// gas.json). No RPC.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "ingest/gas.h"
#include "processing/core/status.h"
#include "processing/core/types.h"
#include "processing/gas/gas_map.h"

namespace hazmap::pipeline {

struct GasOptions {
  bool compensate_lag = true;  // with calibration.json's gas.t90_s (none when 0)
  double lag_smoothing_sigma_s = gas::LagOptions{}.smoothing_sigma_s;
  gas::GasMapOptions map;
  gas::HotspotOptions hotspots;
  double wall_voxel_m = 0.1;  // occupancy of the structure that blocks the kernel
  // Readings further than this outside the trajectory's time span are dropped.
  double max_extrapolation_s = 1.0;
};

struct SpeciesLayer {
  std::string name, unit;     // gas.csv's column and its unit
  std::vector<double> raw;    // as read, one per kept reading
  std::vector<double> value;  // lag-compensated (or raw)
  gas::GasMap map;
  std::vector<gas::GasHotspot> hotspots;
};

struct GasLayer {
  double t90_s = 0;  // the lag compensated for (0: none)
  std::vector<double> stamp_s;
  std::vector<Eigen::Vector3d> inlet_world_m;  // one per kept reading
  std::vector<SpeciesLayer> species;           // concentration columns only
  gas::WallGrid walls;
  GasOptions options;

  const SpeciesLayer* Find(const std::string& species) const;  // as GasLog::Find
};

// trajectory: world <- lidar, sorted (the refined one when there is one).
// structure_world: the map's points (walls), or null for a map without points.
Result<GasLayer> MapGas(const ingest::GasSession& gas, const std::vector<StampedPose>& trajectory,
                        const PointCloud* structure_world, const GasOptions& options,
                        const Interrupter& interrupter);

inline constexpr const char* kGasGrids = "gas.vdb";
inline constexpr const char* kGasManifest = "gas.json";

// map_dir/gas.vdb (per species mean, variance and confidence grids, and the
// walls) and map_dir/gas.json (readings, backgrounds, hotspots, options).
Status WriteGasLayer(const std::filesystem::path& map_dir, const GasLayer& layer);
// nullopt when map_dir has no gas layer.
Result<std::optional<GasLayer>> ReadGasLayer(const std::filesystem::path& map_dir);

}  // namespace hazmap::pipeline
