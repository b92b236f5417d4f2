// Sensor models of the rig: a Livox MID-360-like lidar, a pinhole RGB camera
// with label masks from a faulty 2D segmenter, an IMU, and a lagging gas sensor.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "processing/core/types.h"
#include "sim/scene.h"
#include "sim/walk.h"

namespace hazmap::sim {

struct LidarModel {
  int points_per_frame = 20000;  // MID-360: 200,000 points/s at 10 Hz
  double frame_period_s = 0.1;
  double min_range_m = 0.1, max_range_m = 40.0;
  double elevation_min_deg = -7.0, elevation_max_deg = 52.0;  // azimuth: full 360 deg
  double range_noise_m = 0.02;                                // Gaussian sigma
  double beam_divergence_rad = 0.004;  // footprint probed for mixed-pixel returns
  double mixed_pixel_share = 0.5;      // of returns whose footprint straddles a depth edge
  double depth_edge_m = 0.15;          // range step that makes a footprint mixed
  double outlier_share = 0.002;        // spurious returns (dust, multipath)
};

// One simulated frame in the sensor frame at each point's own time.
struct LidarFrame {
  PointCloud cloud;               // xyz_m, intensity, t_s
  std::vector<uint32_t> outlier;  // indices of spurious returns
  std::vector<uint32_t> mixed;    // indices of mixed-pixel returns
  // Noise-free world point of each non-spurious return (what was really seen).
  std::vector<Eigen::Vector3f> surface_world_m;
};

// Scans frame `index` starting at `stamp_s`; every point's ray leaves from the
// true pose at its own time, so motion distortion is real. Deterministic.
LidarFrame ScanFrame(const Scene& scene, const Walk& walk, const LidarModel& model, uint64_t index,
                     double stamp_s, uint64_t seed);

// The lidar field of view test for a direction in the sensor frame.
bool InLidarFov(const LidarModel& model, const Eigen::Vector3d& dir_sensor);

// Exact visibility: p_world lies in the field of view and range limits of the
// lidar at T_world_lidar, and nothing of the scene blocks the ray to it
// (a surface within `surface_tolerance_m` before p counts as p's own).
bool IsVisible(const Scene& scene, const LidarModel& model, const Eigen::Isometry3d& T_world_lidar,
               const Eigen::Vector3d& p_world, double surface_tolerance_m = 0.05);

struct CameraModel {
  int width = 640, height = 400;
  double fx = 330.0, fy = 330.0, cx = 319.5, cy = 199.5;
  double k1 = -0.06, k2 = 0.012, p1 = 0.0005, p2 = -0.0003;  // radtan ("plumb_bob")
  double rate_hz = 2.0;
  double offset_s = 0.037;  // first image after the first lidar frame (not triggered)
  // Camera (x right, y down, z forward) 5 cm ahead of and 8 cm below the lidar, looking along
  // the lidar's x axis.
  Eigen::Isometry3d T_lidar_camera = DefaultMount();
  static Eigen::Isometry3d DefaultMount();
};

struct CameraImage {
  std::vector<uint8_t> rgb;         // width * height * 3
  std::vector<uint16_t> class_id;   // true class per pixel (0: nothing hit)
  std::vector<uint32_t> instance;   // true instance per pixel
  std::vector<uint16_t> mask;       // the segmenter's label mask (0: none)
  std::vector<uint8_t> confidence;  // its confidence, 0..255
};

struct SegmenterFaults {
  int boundary_shift_px = 2;   // masks shifted by up to this many pixels
  double missed_share = 0.08;  // instances without a mask
  double wrong_share = 0.05;   // instances labelled with a wrong class
  int min_instance_px = 40;    // smaller instances are missed
};

// Renders the view from T_world_camera by ray casting (headlamp, room light,
// exposure variation, sensor noise) and the segmenter's masks. Deterministic.
CameraImage RenderImage(const Scene& scene, const CameraModel& model,
                        const Eigen::Isometry3d& T_world_camera, const SegmenterFaults& faults,
                        uint64_t index, uint64_t seed);

struct ImuModel {
  double rate_hz = 200.0;
  double gyro_noise_rad_s = 0.003, gyro_bias_rad_s = 0.002;
  double accel_noise_mps2 = 0.03, accel_bias_mps2 = 0.02;
  // MID-360's built-in IMU position in the lidar frame.
  Eigen::Vector3d t_lidar_imu_m = Eigen::Vector3d(-0.011, -0.02329, 0.04412);
};

struct ImuSample {
  double stamp_s;
  Eigen::Vector3d accel_mps2;  // specific force in the IMU frame
  Eigen::Vector3d gyro_rad_s;
};

std::vector<ImuSample> SimulateImu(const Walk& walk, const ImuModel& model, uint64_t seed);

// A first-order sensor: dy/dt = (c - y) / tau with tau = T90 / ln 10.
class LaggedSensor {
 public:
  explicit LaggedSensor(double t90_s, double initial = 0.0);
  // Advances by dt_s with the true value c held over the step (exact solution).
  double Step(double c, double dt_s);
  double value() const { return y_; }

 private:
  double tau_s_;
  double y_;
};

}  // namespace hazmap::sim
