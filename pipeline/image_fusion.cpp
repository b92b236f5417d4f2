#include "pipeline/image_fusion.h"

#include <limits>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include "ingest/camera.h"
#include "pipeline/visible_points.h"
#include "processing/spatial/cell_index.h"

namespace hazmap::pipeline {
namespace {

// The image's viewing cone, widened by a fifth for the lens distortion.
struct Frustum {
  double tan_x, tan_y;
  // Can a sphere (camera frame) of radius r hold a point of the cone?
  bool MayHold(const Eigen::Vector3d& c, double r) const {
    return std::abs(c.x()) - tan_x * c.z() <= r * std::sqrt(1 + tan_x * tan_x) &&
           std::abs(c.y()) - tan_y * c.z() <= r * std::sqrt(1 + tan_y * tan_y);
  }
};

// One image made ready for fusion: its pixels, pose and visible points.
struct Prepared {
  size_t k = 0;  // its row in camera/stamps.csv
  bool skipped = false, depth_fallback = false;
  Status error;
  cv::Mat rgb, label, conf;
  Eigen::Isometry3d T_world_camera;
  std::vector<uint32_t> visible;
};

// Prepares images, many at once: where each was taken, its pixels, and the
// map points it can see (the lidar frame's visible volume, or the camera's
// own depth test).
class ImagePreparer {
 public:
  ImagePreparer(const SessionPoses& poses, const SessionCameras& cameras,
                const spatial::CellIndex& cells, const ImageFusionOptions& options)
      : poses_(poses),
        cameras_(cameras),
        cells_(cells),
        options_(options),
        frustum_{1.2 * std::max(cameras.camera.cx, cameras.camera.width - cameras.camera.cx) /
                     cameras.camera.fx,
                 1.2 * std::max(cameras.camera.cy, cameras.camera.height - cameras.camera.cy) /
                     cameras.camera.fy} {}

  // Image p.k; p.skipped or p.error when it cannot be used.
  void Prepare(Prepared& p) {
    Placement at;
    if (!Place(p, at) || !ReadPixels(p)) return;
    p.T_world_camera = at.T_world_lidar * cameras_.camera.T_lidar_camera;
    // Kept per thread: fresh buffers of millions of points each image cost
    // more in page faults than their use.
    Scratch& scratch = scratches_.local();
    Candidates(p, at, scratch);
    if (at.visibility == ImageVisibility::kLidarVolume)
      VisibleByVolume(at, scratch, p);
    else
      VisibleByDepth(scratch, p);
  }

 private:
  struct Placement {
    std::optional<PoseVolume> pose;  // the nearest frame's volume, placed at the image
    ImageVisibility visibility = ImageVisibility::kLidarVolume;
    Eigen::Isometry3d T_world_lidar = Eigen::Isometry3d::Identity();
  };
  struct Scratch {
    std::vector<uint32_t> candidate;
    std::vector<Eigen::Vector3f> candidate_xyz;
    std::vector<uint8_t> inside;
  };

  // Where the image was taken and which test decides what it sees; false
  // when it cannot be placed (outside the walk: skipped).
  bool Place(Prepared& p, Placement& at) const {
    const ingest::CameraFrame& frame = cameras_.frames[p.k];
    PoseSelector selector;
    selector.stamp_s = frame.stamp_s;
    Result<PoseVolume> pose = LoadPoseVolume(poses_, selector, 0.0);
    at.visibility = options_.visibility;
    at.T_world_lidar = Eigen::Isometry3d::Identity();
    if (pose.ok()) {
      at.T_world_lidar = pose->T_world_lidar;
      at.pose = std::move(pose).value();
    } else if (pose.status().code() == StatusCode::kFailedPrecondition) {
      // The nearest frame spans no volume (an RGB-D import's depth frames,
      // nothing in the lidar's field of view): the camera's own depth test.
      at.visibility = ImageVisibility::kCameraDepth;
      at.T_world_lidar = poses_.trajectory->At(frame.stamp_s);
      p.depth_fallback = true;
    } else {
      // Outside the walk: that image cannot be placed; skip it.
      if (pose.status().code() == StatusCode::kOutOfRange)
        p.skipped = true;
      else
        p.error = pose.status();
      return false;
    }
    return true;
  }

  // The image and its masks, checked against the calibration.
  bool ReadPixels(Prepared& p) const {
    const ingest::CameraFrame& frame = cameras_.frames[p.k];
    const cv::Mat rgb_bgr = cv::imread((poses_.raw_dir / frame.image).string(), cv::IMREAD_COLOR);
    if (rgb_bgr.empty() || rgb_bgr.cols != cameras_.camera.width ||
        rgb_bgr.rows != cameras_.camera.height) {
      p.error = InvalidArgument(frame.image + ": unreadable or not " +
                                std::to_string(cameras_.camera.width) + " x " +
                                std::to_string(cameras_.camera.height) + " as calibration says");
      return false;
    }
    cv::cvtColor(rgb_bgr, p.rgb, cv::COLOR_BGR2RGB);
    if (!frame.label.empty()) {
      p.label = cv::imread((poses_.raw_dir / frame.label).string(), cv::IMREAD_UNCHANGED);
      if (p.label.type() != CV_16UC1 || p.label.size != p.rgb.size) {
        p.error = InvalidArgument(frame.label + ": labels must be 16-bit, the image's size");
        return false;
      }
      if (!frame.confidence.empty()) {
        p.conf = cv::imread((poses_.raw_dir / frame.confidence).string(), cv::IMREAD_UNCHANGED);
        if (p.conf.type() != CV_8UC1 || p.conf.size != p.rgb.size) {
          p.error =
              InvalidArgument(frame.confidence + ": confidence must be 8-bit, the image's size");
          return false;
        }
      }
    }
    return true;
  }

  // The points within reach of the camera, in the 1 m cells that meet its
  // viewing frustum (and the volume's box).
  void Candidates(const Prepared& p, const Placement& at, Scratch& scratch) const {
    const Eigen::Isometry3d T_camera_world = p.T_world_camera.inverse();
    const Eigen::Vector3d eye = p.T_world_camera.translation();
    AxisAlignedBox box = {eye.array() - options_.max_range_m, eye.array() + options_.max_range_m};
    if (at.visibility == ImageVisibility::kLidarVolume) {
      const AxisAlignedBox v = at.pose->candidates->Bounds();
      box = {box.min_m.cwiseMax(v.min_m), box.max_m.cwiseMin(v.max_m)};
    }
    const double cell_r = 0.5 * std::sqrt(3.0) + 1e-6;  // a 1 m cell's bounding sphere
    const double reach2 = options_.max_range_m * options_.max_range_m;
    std::vector<uint32_t>& candidate = scratch.candidate;
    std::vector<Eigen::Vector3f>& candidate_xyz = scratch.candidate_xyz;
    candidate.clear(), candidate_xyz.clear();
    for (int64_t z = int64_t(std::floor(box.min_m.z())); z <= int64_t(std::floor(box.max_m.z()));
         ++z)
      for (int64_t y = int64_t(std::floor(box.min_m.y())); y <= int64_t(std::floor(box.max_m.y()));
           ++y)
        for (int64_t x = int64_t(std::floor(box.min_m.x()));
             x <= int64_t(std::floor(box.max_m.x())); ++x) {
          const int64_t cell = cells_.Find(PackVoxelKey(x, y, z));
          if (cell < 0) continue;
          const Eigen::Vector3d c =
              T_camera_world * Eigen::Vector3d(double(x) + 0.5, double(y) + 0.5, double(z) + 0.5);
          if (c.z() < -cell_r || !frustum_.MayHold(c, cell_r)) continue;
          for (uint32_t slot = cells_.begin(size_t(cell)); slot != cells_.end(size_t(cell));
               ++slot) {
            const Eigen::Vector3f q(cells_.x()[slot], cells_.y()[slot], cells_.z()[slot]);
            if ((q.cast<double>() - eye).squaredNorm() > reach2) continue;
            candidate.push_back(cells_.index()[slot]);
            candidate_xyz.push_back(q);
          }
        }
  }

  // The candidates the lidar frame's visible volume holds.
  void VisibleByVolume(const Placement& at, Scratch& scratch, Prepared& p) const {
    std::vector<uint8_t>& inside = scratch.inside;
    const std::vector<uint32_t>& candidate = scratch.candidate;
    const std::vector<Eigen::Vector3f>& candidate_xyz = scratch.candidate_xyz;
    inside.assign(candidate.size(), 0);
    at.pose->volume.Classify(candidate_xyz.data(), candidate_xyz.size(), at.pose->T_world_lidar,
                             inside.data());
    for (size_t j = 0; j < candidate.size(); ++j)
      if (inside[j]) p.visible.push_back(candidate[j]);
  }

  // The candidates no deeper than the nearest projected point within their
  // pixel's 3 x 3 neighbourhood (a z-buffer).
  void VisibleByDepth(const Scratch& scratch, Prepared& p) const {
    const CameraModel& cam = cameras_.camera;
    const Eigen::Isometry3d T_camera_world = p.T_world_camera.inverse();
    const std::vector<uint32_t>& candidate = scratch.candidate;
    const std::vector<Eigen::Vector3f>& candidate_xyz = scratch.candidate_xyz;
    const size_t pixels = size_t(cam.width) * size_t(cam.height);
    std::vector<float> zbuf(pixels, std::numeric_limits<float>::infinity());
    std::vector<float> depth(candidate.size());
    std::vector<int32_t> pixel(candidate.size(), -1);
    for (size_t j = 0; j < candidate.size(); ++j) {
      const Eigen::Vector3d pc = T_camera_world * candidate_xyz[j].cast<double>();
      if (!(pc.z() > 0.05) || pc.z() > options_.max_range_m) continue;
      const std::optional<Eigen::Vector2d> uv = cam.Project(pc);
      if (!uv) continue;
      const int u = int(std::lround(uv->x())), v = int(std::lround(uv->y()));
      if (u < 0 || v < 0 || u >= cam.width || v >= cam.height) continue;
      pixel[j] = v * cam.width + u;
      depth[j] = float(pc.z());
      zbuf[size_t(pixel[j])] = std::min(zbuf[size_t(pixel[j])], depth[j]);
    }
    for (size_t j = 0; j < candidate.size(); ++j) {
      if (pixel[j] < 0) continue;
      const int u = pixel[j] % cam.width, v = pixel[j] / cam.width;
      float nearest = zbuf[size_t(pixel[j])];
      for (int dv = -1; dv <= 1; ++dv)
        for (int du = -1; du <= 1; ++du) {
          const int uu = u + du, vv = v + dv;
          if (uu >= 0 && vv >= 0 && uu < cam.width && vv < cam.height)
            nearest = std::min(nearest, zbuf[size_t(vv) * size_t(cam.width) + size_t(uu)]);
        }
      if (depth[j] <= nearest + options_.depth_tolerance_m + 0.01f * nearest)
        p.visible.push_back(candidate[j]);
    }
  }

  const SessionPoses& poses_;
  const SessionCameras& cameras_;
  const spatial::CellIndex& cells_;
  const ImageFusionOptions& options_;
  const Frustum frustum_;
  tbb::enumerable_thread_specific<Scratch> scratches_;
};

}  // namespace

Result<fusion::FusedPoints> FuseSessionImages(
    const SessionPoses& poses, const SessionCameras& cameras, const PointCloud& world,
    const ImageFusionOptions& options, const Interrupter& interrupter, ImageFusionStats* stats,
    const ImageObserver& observe) {
  const std::vector<ingest::CameraFrame>& images = cameras.frames;
  const CameraModel& cam = cameras.camera;
  // Cells of 1 m: an image's candidate box selects whole cells, then the
  // volume decides point by point. Their points' positions are held in cell
  // order, so an image reads them contiguously, not scattered over the map.
  const spatial::CellIndex cells(world.xyz_m, 1.0);
  fusion::MultiViewFusion fusion(world, cam, options.fusion);

  ImagePreparer preparer(poses, cameras, cells, options);

  // Images are prepared in parallel and fused one at a time in stamp order,
  // so the result does not depend on the thread count.
  ImageFusionStats s;
  Status failure;
  bool cancelled = false;
  size_t next = 0;
  const size_t tokens = 2 * size_t(std::max(1, tbb::this_task_arena::max_concurrency()));
  tbb::parallel_pipeline(
      tokens, tbb::make_filter<void, std::shared_ptr<Prepared>>(
                  tbb::filter_mode::serial_in_order,
                  [&](tbb::flow_control& fc) -> std::shared_ptr<Prepared> {
                    if (next >= images.size() || !failure.ok()) {
                      fc.stop();
                      return nullptr;
                    }
                    if (interrupter.cancelled()) {
                      cancelled = true;
                      fc.stop();
                      return nullptr;
                    }
                    auto p = std::make_shared<Prepared>();
                    p->k = next++;
                    return p;
                  }) &
                  tbb::make_filter<std::shared_ptr<Prepared>, std::shared_ptr<Prepared>>(
                      tbb::filter_mode::parallel,
                      [&](std::shared_ptr<Prepared> p) {
                        preparer.Prepare(*p);
                        return p;
                      }) &
                  tbb::make_filter<std::shared_ptr<Prepared>, void>(
                      tbb::filter_mode::serial_in_order, [&](std::shared_ptr<Prepared> p) {
                        if (!failure.ok()) return;
                        if (!p->error.ok()) {
                          failure = p->error;
                          return;
                        }
                        if (p->skipped) {
                          ++s.skipped;
                          return;
                        }
                        fusion::FusionImage image;
                        image.rgb = p->rgb.ptr<uint8_t>();
                        image.label = p->label.empty() ? nullptr : p->label.ptr<uint16_t>();
                        image.label_confidence = p->conf.empty() ? nullptr : p->conf.ptr<uint8_t>();
                        image.T_world_camera = p->T_world_camera;
                        fusion.Add(image, p->visible);
                        s.depth_fallback += p->depth_fallback;
                        if (observe) observe(p->k, cam, p->T_world_camera, p->visible);
                        s.visible += p->visible.size();
                        ++s.images;
                        interrupter.progress(double(p->k + 1) / double(images.size()),
                                             "image " + std::to_string(p->k + 1) + "/" +
                                                 std::to_string(images.size()));
                      }));
  if (cancelled) return Cancelled("fusion cancelled at image " + std::to_string(next));
  if (!failure.ok()) return failure;
  fusion::FusedPoints fused = fusion.Finish();
  for (uint16_t v : fused.views) s.seen += v > 0;
  if (stats) *stats = s;
  return fused;
}

}  // namespace hazmap::pipeline
