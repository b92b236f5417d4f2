// The job's first stage: every lidar frame read, deskewed, refined against
// the map so far and merged into the accumulated cloud, in frame order.
// Internal to pipeline/process_session.cpp. No RPC.
#pragma once

#include <filesystem>
#include <optional>
#include <vector>

#include "pipeline/process_options.h"
#include "processing/core/status.h"
#include "processing/core/trajectory.h"
#include "processing/core/types.h"
#include "processing/reconstruction/deskew.h"
#include "processing/reconstruction/refine.h"
#include "storage/catalog.h"

namespace hazmap::pipeline {

struct FrameLoopResult {
  PointCloud world_m;               // the accumulated cloud, world frame
  std::vector<StampedPose> placed;  // per frame: the refined pose, or the input's
  uint64_t points_read = 0;         // returns in the frames
  uint64_t points_added = 0;        // returns the accumulator took (in range)
  uint64_t rejected = 0;            // fits that kept the input's motion
};

class FrameLoop {
 public:
  // `imu` in the lidar's axes (ingest::ReadImuInLidarAxes), when the session has one.
  FrameLoop(const std::filesystem::path& raw_dir, const std::vector<storage::FrameRecord>& frames,
            const std::optional<std::vector<reconstruction::ImuMotionSample>>& imu,
            const ProcessOptions& options);

  // Progress per frame; CANCELLED names the frame it stopped at.
  Result<FrameLoopResult> Run(const Interrupter& interrupter);

 private:
  // Deskews `cloud` (frame i, sensor frame) and returns its pose: the fit
  // against the map so far, or the input's motion carried by the last
  // accepted correction. Inserts the frame into the registration map.
  Eigen::Isometry3d RefineFrame(size_t i, PointCloud& cloud);
  // The frame's motion for deskewing, from the IMU, when there is one.
  std::optional<TrajectoryInterpolator> ImuMotion(const PointCloud& cloud, double stamp_s,
                                                  const Eigen::Isometry3d& guess) const;

  const std::filesystem::path raw_dir_;
  const std::vector<storage::FrameRecord>& frames_;
  const std::optional<std::vector<reconstruction::ImuMotionSample>>& imu_;
  const ProcessOptions& options_;
  const TrajectoryInterpolator input_;  // the session's trajectory
  reconstruction::LocalMapRefiner refiner_;
  // The last accepted fit's correction carries over to the next frame's guess.
  Eigen::Isometry3d correction_ = Eigen::Isometry3d::Identity();
  std::vector<StampedPose> placed_;
  uint64_t rejected_ = 0;
  int rejected_in_a_row_ = 0;
};

}  // namespace hazmap::pipeline
