// The fused map as a query product: points binned into 5 cm voxels, each with
// its dominant class, confidence, mean colour and the images that saw it best;
// connected components of a class are its instances. Built once per session
// by the pipeline; served by processing/fusion/label_index.h.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "processing/core/camera.h"
#include "processing/core/region.h"
#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::fusion {

struct LabelMapOptions {
  double voxel_m = 0.05;             // query resolution
  uint32_t min_instance_voxels = 8;  // smaller components keep their class, instance 0
  int views_per_voxel = 4;           // evidence: best images kept per voxel (1..16)

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

// Points binned into voxels of edge voxel_m.
struct PointVoxels {
  double voxel_m = 0.05;
  std::vector<uint64_t> keys;         // PackVoxelKey of each voxel, ascending
  std::vector<uint32_t> point_voxel;  // per point: its voxel's index in `keys`
};
// INVALID_ARGUMENT for a voxel not > 0 or points outside the key range.
Result<PointVoxels> VoxelizePoints(const PointCloud& cloud_world, double voxel_m);

// The images that saw each voxel best, for evidence: per voxel the
// `per_voxel` images with the highest score = points seen × w_dist (the
// fusion's distance weight), counting only voxels whose centre falls in the
// image. Add() is not thread-safe.
class VoxelViews {
 public:
  VoxelViews(const PointCloud& cloud_world, const PointVoxels& voxels, int per_voxel,
             double best_distance_m = 2.5, double distance_falloff_m = 5.0);
  void Add(int32_t image, const CameraModel& camera, const Eigen::Isometry3d& T_world_camera,
           const std::vector<uint32_t>& visible_points);
  int per_voxel() const { return per_voxel_; }
  // per_voxel() image indices for each voxel, best first, -1 for none.
  std::vector<int32_t> Release() { return std::move(image_); }

 private:
  const PointCloud& cloud_;
  const PointVoxels& voxels_;
  int per_voxel_;
  double best_m_, falloff_m_;
  std::vector<int32_t> image_;
  std::vector<float> score_;
  std::vector<uint16_t> seen_;  // scratch: points of the current image per voxel
  std::vector<uint32_t> touched_;
};

struct LabelVoxel {
  uint64_t key = 0;            // PackVoxelKey at the map's voxel_m
  uint16_t label = 0;          // dominant class of the labelled points, 0 = none
  uint32_t points = 0;         // all points in the voxel
  uint32_t label_points = 0;   // points of `label`
  float confidence = 0;        // their mean label confidence
  std::array<uint8_t, 3> rgb;  // mean colour of the points an image saw
  uint32_t instance = 0;       // 0 = none
};

struct LabelInstance {
  uint32_t id = 0;  // 1.. within the map
  uint16_t label = 0;
  AxisAlignedBox bounds_m;  // of its voxels
  Eigen::Vector3d centroid_m = Eigen::Vector3d::Zero();
  uint64_t points = 0;
  uint32_t voxels = 0;
  float mean_confidence = 0;
};

// An image that saw part of the map: where in it, and what its mask said there.
struct ImageEvidence {
  int32_t image = -1;      // row of camera/stamps.csv
  std::string image_path;  // relative to the session: camera/NNNNNN.png
  double stamp_s = 0;
  int u_min = 0, v_min = 0, u_max = 0, v_max = 0;  // pixel box of the projected voxels
  uint32_t voxels = 0;                             // of the selection, seen best from this image
  uint16_t mask_label = 0;    // the mask's most frequent class there (0 = none)
  float mask_share = 0;       // of the projected voxels with that class
  float mask_confidence = 0;  // its mean pixel confidence in [0, 1]
};

struct LabelMap {
  double voxel_m = 0.05;
  std::vector<LabelVoxel> voxels;        // ascending key
  int views_per_voxel = 0;               // 0 = no evidence views
  std::vector<int32_t> views;            // views_per_voxel per voxel (VoxelViews)
  std::vector<LabelInstance> instances;  // id order, id = index + 1

  Eigen::Vector3d Center(const LabelVoxel& v) const;
};

// Instances are 26-connected components of voxels of one class.
Result<LabelMap> BuildLabelMap(const PointCloud& cloud_world, const PointVoxels& voxels,
                               std::vector<int32_t> views, const LabelMapOptions& options,
                               const Interrupter& interrupter);

// Numbers the components in key order and fills the instance table.
void FindInstances(LabelMap& map, uint32_t min_instance_voxels);
// The instance table from the voxels' instance ids (after loading them).
void SummariseInstances(LabelMap& map);

}  // namespace hazmap::fusion
