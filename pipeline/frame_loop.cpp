#include "pipeline/frame_loop.h"

#include <tbb/task_group.h>

#include <algorithm>
#include <chrono>
#include <string>

#include "ingest/pcd.h"
#include "processing/reconstruction/accumulate.h"

namespace hazmap::pipeline {
namespace {

std::vector<StampedPose> InputPoses(const std::vector<storage::FrameRecord>& frames) {
  std::vector<StampedPose> poses;
  for (const storage::FrameRecord& f : frames) poses.push_back(f.pose);
  return poses;
}

// After this many rejected fits in a row (1 s at 10 Hz) the registration map
// follows the input's motion again.
constexpr int kRejectedBeforeMapFollowsInput = 10;

}  // namespace

FrameLoop::FrameLoop(const std::filesystem::path& raw_dir,
                     const std::vector<storage::FrameRecord>& frames,
                     const std::optional<std::vector<reconstruction::ImuMotionSample>>& imu,
                     const ProcessOptions& options)
    : raw_dir_(raw_dir),
      frames_(frames),
      imu_(imu),
      options_(options),
      input_(InputPoses(frames)),
      refiner_(options.refine_options) {}

Result<FrameLoopResult> FrameLoop::Run(const Interrupter& interrupter) {
  FrameLoopResult out;
  reconstruction::VoxelAccumulator acc(options_.accumulate);
  // Each frame merges into the accumulator on another thread while the next
  // one is read and refined: one merge at a time and in frame order, so the
  // cloud is the one a sequential run gives. Returns wait for the merge.
  tbb::task_group merging;
  Status merged = Status::Ok();
  struct WaitOnReturn {
    tbb::task_group& group;
    ~WaitOnReturn() {
      try {
        group.wait();
      } catch (...) {  // the function is already returning an error
      }
    }
  } wait_on_return{merging};
  auto last_report = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  const size_t n = frames_.size();
  for (size_t i = 0; i < n; ++i) {
    if (interrupter.cancelled())
      return Cancelled("processing cancelled at frame " + std::to_string(i));
    const storage::FrameRecord& frame = frames_[i];
    HAZMAP_ASSIGN_OR_RETURN(PointCloud cloud, ingest::ReadPcd(raw_dir_ / frame.path, frame.path));
    out.points_read += cloud.size();
    Eigen::Isometry3d pose = frame.pose.T_world_lidar;
    if (options_.refine && cloud.size() > 0)
      pose = RefineFrame(i, cloud);
    else if (options_.deskew)
      reconstruction::DeskewFrame(cloud, frame.pose.stamp_s, input_, options_.deskew_options);
    placed_.push_back({frame.pose.stamp_s, pose});
    merging.wait();
    HAZMAP_RETURN_IF_ERROR(merged);
    const size_t voxels = acc.voxel_count();  // read while no merge runs
    merging.run(
        [&acc, &merged, points = std::move(cloud), pose] { merged = acc.Add(points, pose); });
    const auto now = std::chrono::steady_clock::now();
    if (now - last_report > std::chrono::milliseconds(200) || i + 1 == n) {
      last_report = now;
      interrupter.progress(double(i + 1) / double(n), "frame " + std::to_string(i + 1) + "/" +
                                                          std::to_string(n) + ", " +
                                                          std::to_string(voxels) + " voxels");
    }
  }
  merging.wait();
  HAZMAP_RETURN_IF_ERROR(merged);
  if (interrupter.cancelled()) return Cancelled("processing cancelled before writing the map");
  out.world_m = acc.Extract();
  out.points_added = acc.points_added();
  out.placed = std::move(placed_);
  out.rejected = rejected_;
  return out;
}

std::optional<TrajectoryInterpolator> FrameLoop::ImuMotion(const PointCloud& cloud, double stamp_s,
                                                           const Eigen::Isometry3d& guess) const {
  if (!options_.deskew || !imu_ || placed_.empty()) return std::nullopt;
  // At the velocity that carries the sensor over the refined poses of the last 0.4 s.
  const StampedPose& a = placed_[placed_.size() - std::min<size_t>(placed_.size(), 5)];
  const StampedPose b = &a != &placed_.back() ? placed_.back() : StampedPose{stamp_s, guess};
  const float duration_s =
      cloud.has_time() ? *std::max_element(cloud.t_s.begin(), cloud.t_s.end()) : 0.0f;
  return reconstruction::ImuFrameMotion(*imu_, a, b, stamp_s, double(duration_s) + 1e-3);
}

Eigen::Isometry3d FrameLoop::RefineFrame(size_t i, PointCloud& cloud) {
  const storage::FrameRecord& frame = frames_[i];
  const double stamp_s = frame.pose.stamp_s;
  const PointCloud original = cloud;
  // The input trajectory's motion since the last accepted fit.
  const Eigen::Isometry3d predicted = correction_ * frame.pose.T_world_lidar;
  Eigen::Isometry3d guess = predicted;
  // The frame's motion for deskewing (the input trajectory's frame-to-frame
  // jitter would bend the frame). Without an IMU: constant velocity from the
  // previous refined pose to this frame's guess, then to its fit in a second
  // pass. With one: as the IMU says; the fit does not change that, so one pass.
  const std::optional<TrajectoryInterpolator> motion = ImuMotion(original, stamp_s, guess);
  auto deskew = [&] {
    cloud = original;
    if (motion)
      reconstruction::DeskewFrame(cloud, stamp_s, *motion, options_.deskew_options);
    else if (placed_.empty())
      reconstruction::DeskewFrame(cloud, stamp_s, input_, options_.deskew_options);
    else
      reconstruction::DeskewFrame(cloud, stamp_s,
                                  TrajectoryInterpolator({placed_.back(), {stamp_s, guess}}),
                                  options_.deskew_options);
  };
  reconstruction::RefineResult fit;
  for (int pass = 0; pass < (options_.deskew && !motion ? 2 : 1); ++pass) {
    if (options_.deskew) deskew();
    fit = refiner_.Refine(cloud, guess);
    if (!fit.accepted) break;
    guess = fit.T_world_lidar;
  }
  Eigen::Isometry3d pose;
  if (fit.accepted) {
    pose = fit.T_world_lidar;
    correction_ = pose * frame.pose.T_world_lidar.inverse();
  } else {
    // Keep the input's pose as the last accepted correction carries it, not
    // the fit, nor the raw input pose (on the `ship` walk the rejected frames
    // sat 2.7 m RMS from the truth that way).
    ++rejected_;
    pose = predicted;
    if (options_.deskew) {
      cloud = original;
      reconstruction::DeskewFrame(cloud, stamp_s, input_, options_.deskew_options);
    }
  }
  // A rejected frame stays out of the registration map (a misplaced one would
  // misplace part of the window, and the fits after it), unless fits keep
  // failing: then the map follows the input's motion again.
  rejected_in_a_row_ = fit.accepted ? 0 : rejected_in_a_row_ + 1;
  if (fit.accepted || rejected_in_a_row_ >= kRejectedBeforeMapFollowsInput)
    refiner_.Insert(cloud, pose);
  return pose;
}

}  // namespace hazmap::pipeline
