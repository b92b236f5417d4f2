// The map points a pose of a session saw: the pose's stored lidar frame,
// deskewed with the session's trajectory, gives the visible volume
// (processing/visibility/visibility.h); the map's points inside it are the answer. Used
// by hazmapd's VisiblePoints and by the offline tools. No RPC.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include "ingest/camera.h"
#include "processing/core/camera.h"
#include "processing/core/region.h"
#include "processing/core/status.h"
#include "processing/core/trajectory.h"
#include "processing/core/types.h"
#include "processing/visibility/visibility.h"
#include "storage/catalog.h"
#include "storage/point_grid.h"

namespace hazmap::pipeline {

// A lidar frame by index, or any time (a camera image's): then the nearest
// frame's volume is placed at the trajectory's pose at that time, as the rig
// would have seen from there.
struct PoseSelector {
  std::optional<uint32_t> frame_index;
  std::optional<double> stamp_s;
};

struct PoseVolume {
  visibility::VisibleVolume volume;
  uint32_t frame_index = 0;
  double frame_stamp_s = 0;
  double stamp_s = 0;                // of the pose asked for
  Eigen::Isometry3d T_world_lidar;   // where the volume is placed
  bool refined_trajectory = false;   // the map's, else the uploaded one
  visibility::LidarFov volume_fov;   // as the volume was built (calibration, max range)
  std::optional<Region> candidates;  // the map points worth testing
};

// What every pose of a session shares: its frames, the trajectory (the
// map's refined one when there is one) and the lidar's field of view. Load it
// once to place many poses (a session's images).
struct SessionPoses {
  std::filesystem::path raw_dir;
  std::vector<storage::FrameRecord> frames;
  std::shared_ptr<const TrajectoryInterpolator> trajectory;
  bool refined_trajectory = false;
  visibility::LidarFov fov;  // from raw_dir/calibration.json
};
Result<SessionPoses> LoadSessionPoses(const std::filesystem::path& raw_dir,
                                      const std::vector<storage::FrameRecord>& frames,
                                      const std::filesystem::path& map_dir);
// A session's camera and images placed on its trajectory.
struct SessionCameras {
  CameraModel camera;
  std::vector<ingest::CameraFrame> frames;        // camera/stamps.csv rows
  std::vector<Eigen::Isometry3d> T_world_camera;  // per frame
};
// The camera and images of `session.raw_dir`, placed on `session`'s
// trajectory. INVALID_ARGUMENT when the session has no camera.
Result<SessionCameras> LoadSessionCameras(const SessionPoses& session);
// As below, from loaded session poses; safe to call from many threads.
Result<PoseVolume> LoadPoseVolume(const SessionPoses& session, const PoseSelector& selector,
                                  double max_range_m,
                                  const visibility::VisibleVolumeOptions& options = {});

// `frames`: the session's frames (catalog order); `map_dir` may hold the
// refined trajectory. The field of view comes from raw_dir/calibration.json;
// `options.fov` is replaced by it. `max_range_m` > 0 cuts the volume's reach.
Result<PoseVolume> LoadPoseVolume(const std::filesystem::path& raw_dir,
                                  const std::vector<storage::FrameRecord>& frames,
                                  const std::filesystem::path& map_dir,
                                  const PoseSelector& selector, double max_range_m,
                                  const visibility::VisibleVolumeOptions& options = {});

struct VisibleCounts {
  uint64_t tested = 0;   // map points in the candidate box
  uint64_t visible = 0;  // sent to `visit`
};

// Calls `visit` with chunks of up to `chunk_points` visible points of `grid`
// (with its attributes) until it returns false. Cancelled work stops at the
// next chunk with CANCELLED.
Result<VisibleCounts> VisitVisiblePoints(const storage::PointGrid& grid, const PoseVolume& pose,
                                         size_t chunk_points, const Interrupter& interrupter,
                                         const std::function<bool(const PointCloud&)>& visit);

}  // namespace hazmap::pipeline
