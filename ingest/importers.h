// Writers of complete format-v1 sessions: importers of real recordings and a
// small hand-made sample for the quickstart and tests.
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::ingest {

// Converts BALM's benchmark_realworld layout (fullN.pcd frames in the sensor
// frame, alidarPose.csv with one 4x4 world <- sensor block per frame, stamp in
// the last row) into a session at `out_dir` (created; must not exist).
Status ImportBalm(const std::filesystem::path& balm_dir, const std::filesystem::path& out_dir,
                  const Interrupter& interrupter = {});

// fast_gicp's scan pair (data/*.pcd + relative.txt): the target scan at the
// origin, the source scan at relative.txt's T_target_source. The recording
// keeps no stamps; the frames are given 0.1 s apart.
Status ImportGicpPair(const std::filesystem::path& dir, const std::filesystem::path& out_dir);

struct PcdFramesOptions {
  // Intrinsics of the camera that took organized RGB-D clouds (PrimeSense defaults).
  double fx = 525.0, fy = 525.0, cx = 319.5, cy = 239.5;
  double frame_period_s = 0.1;  // when a file name carries no time
};
// PCD frames from one static sensor (PCL's Kinect captures): identity poses,
// non-finite points dropped, stamps from frame_YYYYMMDDTHHMMSS.ffffff names.
// Organized clouds with an rgb/rgba field also give the camera layer.
Status ImportPcdFrames(const std::vector<std::filesystem::path>& files,
                       const std::filesystem::path& out_dir, const PcdFramesOptions& options);

struct RgbdOptions {
  double fx = 525.0, fy = 525.0, cx = 319.5, cy = 239.5;
  double depth_scale_m = 0.001;  // per depth unit
  int stride_px = 2;             // every n-th pixel of the depth image becomes a point
  double max_depth_m = 6.0;
};
// An RGB-D sequence in the fountain_rgbd layout (image/*.jpg, depth/*.png,
// scene/key.log camera-to-world): depth frames become lidar/ frames in the
// depth camera's frame, colour images the camera layer. Files are paired by
// sorted order; stamps come from the "<frame>-<microseconds>" names.
Status ImportRgbdSequence(const std::filesystem::path& dir, const std::filesystem::path& out_dir,
                          const RgbdOptions& options, const Interrupter& interrupter = {});

// One DronePilot flight (Time ms, X, Y, Z, Gas1L, Gas1R): the trajectory at the
// log rate, gas.csv resampled to 1 Hz (last reading held), and empty lidar
// frames, one per pose: the drone carries no lidar.
Status ImportDronePilotGas(const std::filesystem::path& csv, const std::filesystem::path& out_dir);

// A GLIM-style dump: traj_lidar.txt (TUM, world <- lidar) and one cloud per
// pose, in frames/ (or the directory itself), as .pcd or .bin (float32 x y z).
Status ImportGlimDump(const std::filesystem::path& dir, const std::filesystem::path& out_dir,
                      const Interrupter& interrupter = {});

// A KITTI odometry sequence: velodyne/NNNNNN.bin (float32 x y z reflectance),
// times.txt, calib.txt (Tr: velodyne -> camera 0) and the poses file (camera 0
// in the first camera frame, 3x4 row-major per line).
Status ImportKitti(const std::filesystem::path& sequence_dir,
                   const std::filesystem::path& poses_file, const std::filesystem::path& out_dir,
                   const Interrupter& interrupter = {});

struct SampleSessionOptions {
  uint32_t frames = 6;
  uint32_t rings = 32;           // elevation samples over -7..+52 deg (MID-360 field of view)
  uint32_t azimuth_steps = 720;  // samples per ring over 360 deg
  double range_noise_m = 0.01;   // Gaussian sigma
  uint64_t seed = 1;
};

// A hand-made scene: an 8 x 5 x 3 m room with a 1 m pillar, scanned from a
// short straight walk. Deterministic for a seed.
Status WriteSampleSession(const std::filesystem::path& out_dir,
                          const SampleSessionOptions& options);

}  // namespace hazmap::ingest
