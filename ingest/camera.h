// calibration.json's camera and camera/stamps.csv (README, "Session format").
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "processing/core/camera.h"
#include "processing/core/status.h"

namespace hazmap::ingest {

// "camera" {width, height, fx, fy, cx, cy, distortion {model: radtan|none, coeffs
// [k1 k2 p1 p2]}} and "T_lidar_camera"; nullopt when there is no camera.
Result<std::optional<CameraModel>> ParseCameraModel(const std::string& text,
                                                    const std::string& name);

// The session's calibration.json's camera (nullopt when it has none).
Result<std::optional<CameraModel>> ReadCameraModel(const std::filesystem::path& session_dir);

struct CameraFrame {
  uint32_t index = 0;
  double stamp_s = 0;
  std::string image;       // relative to the session: camera/NNNNNN.png|jpg
  std::string label;       // labels/NNNNNN.png, empty when absent
  std::string confidence;  // labels/NNNNNN_conf.png, empty when absent
};

// camera/stamps.csv ("index,stamp", stamps increasing) with the files found
// for each index; an image missing for a listed index is an error.
Result<std::vector<CameraFrame>> ReadCameraFrames(const std::filesystem::path& session_dir);

// An image's width and height from its PNG or JPEG header, without decoding
// it: INVALID_ARGUMENT naming `name` for another format or a cut header.
struct ImageSize {
  int width = 0, height = 0;
};
Result<ImageSize> ReadImageSize(const std::filesystem::path& path, const std::string& name);

// The camera's images and masks as processing will read them: every listed
// image (and mask) of the calibration's size, checked from the headers only;
// classes.json readable. For the commit, so a bad one is refused there.
Status ValidateCameraFiles(const std::filesystem::path& session_dir, const CameraModel& camera);

// classes.json: [{"id": 1.., "name", "color": [r, g, b]}]. Empty when the
// session has none; ids must be unique and in 1..65535, names non-empty.
struct SurfaceClass {
  uint16_t id = 0;
  std::string name;
  std::array<uint8_t, 3> colour{128, 128, 128};
};
Result<std::vector<SurfaceClass>> ReadSurfaceClasses(const std::filesystem::path& session_dir);

}  // namespace hazmap::ingest
