// A pinhole camera with radial-tangential ("radtan", OpenCV's plumb_bob
// k1 k2 p1 p2) distortion, and where it sits on the rig.
#pragma once

#include <Eigen/Geometry>
#include <optional>

namespace hazmap {

struct CameraModel {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0;                             // all 0: no distortion
  Eigen::Isometry3d T_lidar_camera = Eigen::Isometry3d::Identity();  // x right, y down, z forward

  // The pixel (u right, v down, centre of pixel (0,0) at 0,0) of a point in
  // the camera frame; nullopt behind the camera or outside the image.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& p_camera) const;
};

}  // namespace hazmap
