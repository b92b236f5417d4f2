// The simulator's ground truth on disk (DIR/truth/, never listed in
// session.json, so never uploaded) and its loader for `hazmap eval`.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"
#include "sim/gas.h"
#include "sim/scene.h"
#include "sim/sensors.h"

namespace hazmap::sim {

inline constexpr const char* kTruthDir = "truth";

// A return the truth marks: spurious (outlier) or mixed at a depth edge.
struct PointFlag {
  uint32_t frame = 0, index = 0;
  char kind = 'o';  // 'o' outlier, 'm' mixed pixel
};

struct Truth {
  std::string preset;
  uint64_t seed = 0;
  Scene scene;  // built
  LidarModel lidar;
  std::vector<StampedPose> trajectory;  // true world <- lidar at every frame stamp
  std::vector<PointFlag> flags;
  // Noise-free points of the surfaces the lidar really saw, one per truth voxel.
  std::vector<Eigen::Vector3f> observed_surface_m;
  double observed_surface_voxel_m = 0.02;
  bool has_gas = false;
  GasField gas;
  std::vector<std::string> label_images;  // truth/labels/NNNNNN.png, by camera index
};

Status WriteSceneJson(const std::filesystem::path& path, const Scene& scene);
Result<Scene> ReadSceneJson(const std::filesystem::path& path);
std::string GasFieldJson(const GasField& field);

// Loads DIR/truth/ of a simulated session directory DIR.
Result<Truth> LoadTruth(const std::filesystem::path& dir);

}  // namespace hazmap::sim
