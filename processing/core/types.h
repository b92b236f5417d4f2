// Core in-memory types shared by ingest, processing, storage and the server.
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string_view>
#include <vector>

namespace hazmap {

// Structure-of-arrays point cloud. `xyz_m` is always present; the optional
// attribute arrays are either empty or the same length as `xyz_m`.
struct PointCloud {
  std::vector<Eigen::Vector3f> xyz_m;
  std::vector<float> intensity;  // sensor units, as recorded
  std::vector<float> t_s;        // per-point time offset from the frame stamp, s
  // Accumulated clouds: how many raw returns each point stands for (its voxel's count).
  std::vector<uint32_t> count;
  // Unit surface normals in the cloud's frame, facing the sensor that saw the point.
  std::vector<Eigen::Vector3f> normal;
  // Fused from the images (processing/fusion/fusion.h): 8-bit RGB, class id (0 =
  // none) and its confidence in [0, 1].
  std::vector<std::array<uint8_t, 3>> rgb;
  std::vector<uint16_t> label;
  std::vector<float> label_confidence;

  size_t size() const { return xyz_m.size(); }
  bool has_intensity() const { return !intensity.empty(); }
  bool has_time() const { return !t_s.empty(); }
  bool has_normal() const { return !normal.empty(); }
  bool has_rgb() const { return !rgb.empty(); }
  bool has_label() const { return !label.empty(); }
};

// A pose of the lidar in the world frame at a time (TUM / GLIM traj_lidar.txt).
struct StampedPose {
  double stamp_s = 0.0;
  Eigen::Isometry3d T_world_lidar = Eigen::Isometry3d::Identity();
};

// Cancellation in, progress out: passed to every long algorithm. Either
// callback may be empty.
struct Interrupter {
  std::function<bool()> is_cancelled;
  // fraction in [0, 1] within the current stage
  std::function<void(double fraction, std::string_view message)> on_progress;

  bool cancelled() const { return is_cancelled && is_cancelled(); }
  void progress(double fraction, std::string_view message) const {
    if (on_progress) on_progress(fraction, message);
  }
};

}  // namespace hazmap
