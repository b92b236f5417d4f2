#include "pipeline/visible_points.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "ingest/pcd.h"
#include "ingest/session.h"
#include "pipeline/process_session.h"
#include "processing/reconstruction/deskew.h"

namespace hazmap::pipeline {
namespace {

// The frame nearest to `stamp_s` in the stamp-sorted `frames`.
size_t NearestFrame(const std::vector<storage::FrameRecord>& frames, double stamp_s) {
  auto it =
      std::lower_bound(frames.begin(), frames.end(), stamp_s,
                       [](const storage::FrameRecord& f, double t) { return f.pose.stamp_s < t; });
  if (it == frames.end()) return frames.size() - 1;
  const size_t i = static_cast<size_t>(it - frames.begin());
  if (i > 0 && stamp_s - frames[i - 1].pose.stamp_s < it->pose.stamp_s - stamp_s) return i - 1;
  return i;
}

}  // namespace

Result<SessionPoses> LoadSessionPoses(const std::filesystem::path& raw_dir,
                                      const std::vector<storage::FrameRecord>& frames,
                                      const std::filesystem::path& map_dir) {
  if (frames.empty()) return FailedPrecondition("the session has no lidar frames");
  SessionPoses out;
  out.raw_dir = raw_dir;
  out.frames = frames;
  std::vector<StampedPose> poses;
  const std::filesystem::path refined_path = map_dir / kRefinedTrajectory;
  std::error_code ec;
  if (std::filesystem::exists(refined_path, ec)) {
    Result<std::vector<StampedPose>> refined = ingest::ReadTumTrajectory(refined_path);
    if (!refined.ok()) return refined.status();
    if (refined->size() != frames.size())
      return DataLoss(refined_path.string() + " has " + std::to_string(refined->size()) +
                      " poses for " + std::to_string(frames.size()) + " frames");
    poses = std::move(refined).value();
    out.refined_trajectory = true;
  } else {
    for (const storage::FrameRecord& f : frames) poses.push_back(f.pose);
  }
  out.trajectory = std::make_shared<const TrajectoryInterpolator>(std::move(poses));
  HAZMAP_ASSIGN_OR_RETURN(visibility::LidarFov fov, ingest::ReadLidarFov(raw_dir));
  out.fov = fov;
  return out;
}

Result<SessionCameras> LoadSessionCameras(const SessionPoses& session) {
  HAZMAP_ASSIGN_OR_RETURN(std::optional<CameraModel> camera,
                          ingest::ReadCameraModel(session.raw_dir));
  if (!camera) return InvalidArgument("calibration.json has no camera: the session has no images");
  SessionCameras out;
  out.camera = *camera;
  HAZMAP_ASSIGN_OR_RETURN(out.frames, ingest::ReadCameraFrames(session.raw_dir));
  for (const ingest::CameraFrame& f : out.frames)
    out.T_world_camera.push_back(session.trajectory->At(f.stamp_s) * out.camera.T_lidar_camera);
  return out;
}

Result<PoseVolume> LoadPoseVolume(const std::filesystem::path& raw_dir,
                                  const std::vector<storage::FrameRecord>& frames,
                                  const std::filesystem::path& map_dir,
                                  const PoseSelector& selector, double max_range_m,
                                  const visibility::VisibleVolumeOptions& options) {
  HAZMAP_ASSIGN_OR_RETURN(SessionPoses session, LoadSessionPoses(raw_dir, frames, map_dir));
  return LoadPoseVolume(session, selector, max_range_m, options);
}

Result<PoseVolume> LoadPoseVolume(const SessionPoses& session, const PoseSelector& selector,
                                  double max_range_m,
                                  const visibility::VisibleVolumeOptions& options) {
  const std::vector<storage::FrameRecord>& frames = session.frames;
  const std::filesystem::path& raw_dir = session.raw_dir;
  if (frames.empty()) return FailedPrecondition("the session has no lidar frames");
  if (selector.frame_index.has_value() == selector.stamp_s.has_value())
    return InvalidArgument("choose the pose by frame index or by stamp, exactly one of them");
  if (!(max_range_m >= 0) || !std::isfinite(max_range_m))
    return InvalidArgument("max_range_m must be >= 0 (0 = the lidar's range)");
  size_t k = 0;
  if (selector.frame_index) {
    if (*selector.frame_index >= frames.size())
      return OutOfRange("pose " + std::to_string(*selector.frame_index) + " does not exist: the " +
                        "session has frames 0.." + std::to_string(frames.size() - 1));
    k = *selector.frame_index;
  } else {
    const double t = *selector.stamp_s;
    if (!std::isfinite(t)) return InvalidArgument("stamp_s must be finite");
    const double margin = 1.0;  // s: a camera image may trail the last frame a little
    if (t < frames.front().pose.stamp_s - margin || t > frames.back().pose.stamp_s + margin)
      return OutOfRange("stamp " + std::to_string(t) + " is outside the session's frames (" +
                        std::to_string(frames.front().pose.stamp_s) + " .. " +
                        std::to_string(frames.back().pose.stamp_s) + " s)");
    k = NearestFrame(frames, t);
  }

  PoseVolume out;
  out.refined_trajectory = session.refined_trajectory;
  const TrajectoryInterpolator& trajectory = *session.trajectory;
  visibility::VisibleVolumeOptions vo = options;
  vo.fov = session.fov;
  if (max_range_m > 0) vo.fov.max_range_m = std::min(vo.fov.max_range_m, max_range_m);
  if (!(vo.fov.max_range_m > vo.fov.min_range_m))
    return InvalidArgument("max_range_m " + std::to_string(max_range_m) +
                           " is below the lidar's minimum range");

  HAZMAP_ASSIGN_OR_RETURN(PointCloud frame,
                          ingest::ReadPcd(raw_dir / frames[k].path, frames[k].path));
  out.frame_index = static_cast<uint32_t>(k);
  out.frame_stamp_s = frames[k].pose.stamp_s;
  reconstruction::DeskewFrame(frame, out.frame_stamp_s, trajectory);
  Result<visibility::VisibleVolume> volume = visibility::VisibleVolume::Build(frame.xyz_m, vo);
  if (!volume.ok())
    return FailedPrecondition("frame " + std::to_string(k) + " (" + frames[k].path +
                              "): " + volume.status().message());
  out.volume = std::move(volume).value();
  out.volume_fov = vo.fov;
  out.stamp_s = selector.stamp_s.value_or(out.frame_stamp_s);
  out.T_world_lidar = trajectory.At(out.stamp_s);

  // Candidates: the volume's box in the sensor frame, cut to the reach.
  Eigen::AlignedBox3f box = out.volume.bounds_sensor();
  const float reach = static_cast<float>(vo.fov.max_range_m);
  box = box.intersection(
      Eigen::AlignedBox3f(Eigen::Vector3f::Constant(-reach), Eigen::Vector3f::Constant(reach)));
  OrientedBox obb;
  obb.center_m = out.T_world_lidar * box.center().cast<double>();
  obb.half_extents_m = 0.5 * box.sizes().cast<double>();
  obb.rotation = Eigen::Quaterniond(out.T_world_lidar.rotation());
  HAZMAP_ASSIGN_OR_RETURN(Region region, Region::FromOriented(obb));
  out.candidates = region;
  return out;
}

Result<VisibleCounts> VisitVisiblePoints(const storage::PointGrid& grid, const PoseVolume& pose,
                                         size_t chunk_points, const Interrupter& interrupter,
                                         const std::function<bool(const PointCloud&)>& visit) {
  chunk_points = std::max<size_t>(chunk_points, 1);
  VisibleCounts counts;
  PointCloud out;
  std::vector<uint8_t> visible;
  bool stopped = false, cancelled = false;
  auto flush = [&] {
    if (out.size() == 0) return;
    counts.visible += out.size();
    if (!visit(out)) stopped = true;
    out.xyz_m.clear();
    out.intensity.clear();
    out.normal.clear();
  };
  // Read in chunks larger than the answer's: most candidates are not visible.
  grid.VisitRegion(*pose.candidates, 4 * chunk_points, UINT64_MAX, [&](const PointCloud& c) {
    if (interrupter.cancelled()) {
      cancelled = true;
      return false;
    }
    counts.tested += c.size();
    visible.resize(c.size());
    pose.volume.Classify(c.xyz_m.data(), c.size(), pose.T_world_lidar, visible.data());
    for (size_t i = 0; i < c.size() && !stopped; ++i) {
      if (!visible[i]) continue;
      out.xyz_m.push_back(c.xyz_m[i]);
      if (c.has_intensity()) out.intensity.push_back(c.intensity[i]);
      if (c.has_normal()) out.normal.push_back(c.normal[i]);
      if (out.size() >= chunk_points) flush();
    }
    return !stopped;
  });
  if (cancelled)
    return Cancelled("visible points: cancelled after " + std::to_string(counts.tested) +
                     " points tested");
  if (!stopped) flush();
  return counts;
}

}  // namespace hazmap::pipeline
