// `hazmap simulate`: a whole rig session in format v1 plus its ground truth.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include "processing/core/status.h"
#include "processing/core/types.h"
#include "sim/sensors.h"
#include "sim/ship.h"
#include "sim/walk.h"

namespace hazmap::sim {

struct SimulateOptions {
  std::string preset = "tiny";
  uint64_t seed = 1;
  uint32_t frames = 100;  // lidar frames at the lidar's frame period
  ShipOptions ship;
  WalkOptions walk;
  LidarModel lidar;
  bool camera = true;  // images, label masks, classes.json
  CameraModel camera_model;
  SegmenterFaults segmenter;
  bool imu = true;
  ImuModel imu_model;
  bool gas = true;
  int gas_sources = 1;
  double gas_t90_s = 15.0;
  double gas_noise_ppm = 0.5;  // plus 2 % of the reading
  Eigen::Vector3d gas_inlet_lidar_m = Eigen::Vector3d(0.0, 0.1, -0.15);
  // SLAM-like error of the trajectory written to the session (truth keeps the exact one):
  double drift_per_m = 0.005;                  // translation drift per metre walked (random walk)
  double yaw_drift_rad_per_m = 0.0004;         // heading drift per metre
  double jitter_m = 0.01, jitter_rad = 0.002;  // per-frame noise
  // Voxel of truth/observed_surface.pcd (completeness reference), m.
  double observed_surface_voxel_m = 0.02;
  int threads = 0;  // 0: all cores
};

// tiny: 100 frames (10 s), small: 1,000 frames, ship: 19,380 frames over a
// three-deck ship (~775 m walked).
Result<SimulateOptions> PresetOptions(const std::string& preset);

struct SimulateSummary {
  uint32_t frames = 0;
  uint64_t points = 0, outliers = 0, mixed = 0;
  uint32_t images = 0;
  uint64_t imu_samples = 0, gas_readings = 0;
  double walk_length_m = 0, duration_s = 0;
  size_t primitives = 0, compartments = 0;
  uint64_t observed_surface_points = 0;
};

// Writes the session to `out_dir` (must not exist) and its truth to
// `out_dir/truth/`. Frames stream to disk; memory is bounded by a batch of
// frames and the observed-surface voxel set.
Result<SimulateSummary> Simulate(const SimulateOptions& options,
                                 const std::filesystem::path& out_dir,
                                 const Interrupter& interrupter = {});

}  // namespace hazmap::sim
