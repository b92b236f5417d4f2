// imu.csv and calibration.json's T_lidar_imu (README, "Session format").
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "processing/core/status.h"
#include "processing/reconstruction/deskew.h"

namespace hazmap::ingest {

struct ImuSample {
  double stamp_s = 0;
  Eigen::Vector3d accel_mps2 = Eigen::Vector3d::Zero();  // IMU frame
  Eigen::Vector3d gyro_rad_s = Eigen::Vector3d::Zero();  // IMU frame
};

// Header "stamp,ax,ay,az,gx,gy,gz"; stamps strictly increasing; every cell
// finite. Errors name the line and column.
Result<std::vector<ImuSample>> ParseImuCsv(const std::string& text, const std::string& name);

// The session's IMU in the lidar's axes (rotated by calibration.json's
// T_lidar_imu; identity when absent), for deskewing; nullopt when the session
// has no imu.csv. The lever arm is left out: at a few centimetres it adds
// well under a millimetre over one frame.
Result<std::optional<std::vector<reconstruction::ImuMotionSample>>> ReadImuInLidarAxes(
    const std::filesystem::path& session_dir);

}  // namespace hazmap::ingest
