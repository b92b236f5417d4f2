// Which map points a lidar pose saw: the visible volume of seed 1 ("Visible
// point filtering"). One frame's own points are visible by definition; the
// convex hull of their unit directions (their spherical Delaunay
// triangulation) covers the field of view, and lifting each hull vertex back
// to its range (plus a margin) gives a watertight star-shaped volume around
// the sensor. A map point is visible when it lies inside that volume and in
// the lidar's field of view.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::visibility {

// The lidar's field of view (calibration.json "lidar"); azimuth centred on +x.
struct LidarFov {
  double elevation_min_deg = -7.0;  // Livox MID-360
  double elevation_max_deg = 52.0;
  double horizontal_deg = 360.0;
  double min_range_m = 0.1;
  double max_range_m = 40.0;

  bool Contains(const Eigen::Vector3d& dir_sensor) const;  // direction only
};

struct VisibleVolumeOptions {
  LidarFov fov;
  // Each vertex's range becomes the mean of its own and its hull neighbours'
  // that differ from it by at most this (the same surface), m: averaging ~6
  // returns of MID-360 noise (sigma 2 cm) leaves ~0.8 cm. 0 = off.
  double smoothing_step_m = 0.05;
  // Each hull vertex is then pushed out along its ray by this much, m. It must
  // cover the frame's remaining noise and the map's own misregistration
  // against the frame. On the simulator's small preset (docs/BENCHMARKS.md):
  // the ship-mapping paper's 2.5 cm keeps ~0.90 of the visible points; 5 cm keeps 0.92 of a
  // processed map's at 0.97 precision; the cost is that backs of plates
  // thinner than the margin count as seen.
  double expansion_m = 0.05;
  // Resolution of the direction lookup: bins per cube-map face edge. 512 gives
  // 0.18 deg bins, five times finer than a MID-360 frame's point spacing.
  int face_bins = 512;
  // Ignores frame points closer than this (the rig, the operator).
  double min_point_range_m = 0.1;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

// The visible volume of one frame, in the sensor frame of that frame. Place it
// at any pose (the frame's own, or a camera time's) with T_world_sensor.
class VisibleVolume {
 public:
  VisibleVolume() = default;  // empty: contains nothing
  // `frame_sensor`: one deskewed frame in its sensor frame. Needs >= 4 points
  // in the field of view that are not all on one plane through the sensor.
  static Result<VisibleVolume> Build(const std::vector<Eigen::Vector3f>& frame_sensor,
                                     const VisibleVolumeOptions& options = {});

  bool Contains(const Eigen::Vector3f& p_sensor) const;
  // Marks visible[i] = 1 for each visible points_world[i] (else 0), with the
  // volume placed at T_world_sensor; returns how many are visible. One thread.
  size_t Classify(const Eigen::Vector3f* points_world, size_t count,
                  const Eigen::Isometry3d& T_world_sensor, uint8_t* visible) const;

  // Bounds of the volume in the sensor frame (contains the origin).
  const Eigen::AlignedBox3f& bounds_sensor() const { return bounds_sensor_; }
  size_t triangle_count() const { return planes_.size(); }

 private:
  int BinOf(const Eigen::Vector3f& p) const;

  // Per hull triangle: outward normal n and offset c; inside when n.p <= c.
  std::vector<Eigen::Vector4f> planes_;
  // Per direction bin (6 faces x face_bins^2): triangle index or kNoTriangle.
  std::vector<uint32_t> bin_triangle_;
  int face_bins_ = 0;
  float min_range2_ = 0.f, max_range2_ = 0.f;
  Eigen::AlignedBox3f bounds_sensor_;
};

}  // namespace hazmap::visibility
