// A session's images fused onto its map points: for each image, the map
// points the nearest lidar frame's visible volume holds at the image's pose
// (visible_points.h), then processing/fusion/fusion.h. No RPC.
#pragma once

#include <filesystem>
#include <functional>
#include <vector>

#include "pipeline/visible_points.h"
#include "processing/core/status.h"
#include "processing/fusion/fusion.h"
#include "storage/catalog.h"

namespace hazmap::pipeline {

// Which map points an image can see.
enum class ImageVisibility {
  // The nearest lidar frame's visible volume at the image's pose (the ship-mapping paper). It
  // knows only what the lidar saw: the MID-360 sees no floor near the rig.
  // Images whose frame spans no volume fall back to kCameraDepth.
  kLidarVolume,
  // A depth test from the camera: points no further than the nearest point
  // projected within a pixel's 3 x 3 neighbourhood, plus a tolerance.
  kCameraDepth,
};

struct ImageFusionOptions {
  fusion::FusionOptions fusion;
  ImageVisibility visibility = ImageVisibility::kLidarVolume;
  double max_range_m = 15.0;        // points further from the camera are not fused
  double depth_tolerance_m = 0.03;  // plus 1 % of the depth
};

struct ImageFusionStats {
  size_t images = 0;
  uint64_t visible = 0;       // point-image pairs the volumes let through
  uint64_t seen = 0;          // points at least one image saw
  size_t skipped = 0;         // images outside the walk
  size_t depth_fallback = 0;  // images whose frame spans no volume: camera depth test instead
};

// Called after each fused image with its row in camera/stamps.csv, the
// camera, its pose and the points its visibility test let through.
using ImageObserver = std::function<void(size_t image, const CameraModel& camera,
                                         const Eigen::Isometry3d& T_world_camera,
                                         const std::vector<uint32_t>& visible)>;

// world: the map's points (with normals for the view weights), `session`
// its frames and trajectory, `cameras` its camera and images (both loaded
// once by the caller; visible_points.h).
Result<fusion::FusedPoints> FuseSessionImages(
    const SessionPoses& session, const SessionCameras& cameras, const PointCloud& world,
    const ImageFusionOptions& options, const Interrupter& interrupter,
    ImageFusionStats* stats = nullptr, const ImageObserver& observe = {});

}  // namespace hazmap::pipeline
