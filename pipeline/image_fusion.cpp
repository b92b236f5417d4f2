#include "pipeline/image_fusion.h"

#include <fstream>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "ingest/camera.h"
#include "pipeline/visible_points.h"
#include "processing/neighbours.h"

namespace hazmap::pipeline {

Result<FusedPoints> FuseSessionImages(const std::filesystem::path& raw_dir,
                                      const std::vector<storage::FrameRecord>& frames,
                                      const std::filesystem::path& map_dir, const PointCloud& world,
                                      const ImageFusionOptions& options,
                                      const Interrupter& interrupter, ImageFusionStats* stats,
                                      const ImageObserver& observe) {
  std::ifstream in(raw_dir / "calibration.json");
  std::stringstream text;
  text << in.rdbuf();
  Result<std::optional<CameraModel>> camera =
      ingest::ParseCameraModel(text.str(), "calibration.json");
  if (!camera.ok()) return camera.status();
  if (!*camera) return InvalidArgument("calibration.json has no camera: nothing to fuse");
  Result<std::vector<ingest::CameraFrame>> images = ingest::ReadCameraFrames(raw_dir);
  if (!images.ok()) return images.status();
  // Cells of 1 m: an image's candidate box selects whole cells, then the
  // volume decides point by point.
  const PointBuckets buckets(world, 1.0);
  MultiViewFusion fusion(world, **camera, options.fusion);
  const CameraModel& cam = **camera;
  std::vector<float> depth, zbuf;
  std::vector<int32_t> pixel;
  ImageFusionStats s;
  std::vector<Eigen::Vector3f> candidate_xyz;
  std::vector<uint32_t> candidate, visible;
  std::vector<uint8_t> inside;
  for (size_t k = 0; k < images->size(); ++k) {
    if (interrupter.cancelled()) return Cancelled("fusion cancelled at image " + std::to_string(k));
    const ingest::CameraFrame& frame = (*images)[k];
    PoseSelector at;
    at.stamp_s = frame.stamp_s;
    Result<PoseVolume> pose = LoadPoseVolume(raw_dir, frames, map_dir, at, 0.0);
    if (!pose.ok()) {
      // Outside the walk, or a frame that spans no volume (nothing in the
      // lidar's field of view): that image cannot be placed; skip it.
      const StatusCode code = pose.status().code();
      if (code == StatusCode::kOutOfRange || code == StatusCode::kFailedPrecondition) {
        ++s.skipped;
        continue;
      }
      return pose.status();
    }
    const cv::Mat rgb_bgr = cv::imread((raw_dir / frame.image).string(), cv::IMREAD_COLOR);
    if (rgb_bgr.empty() || rgb_bgr.cols != (*camera)->width || rgb_bgr.rows != (*camera)->height)
      return InvalidArgument(frame.image + ": unreadable or not " +
                             std::to_string((*camera)->width) + " x " +
                             std::to_string((*camera)->height) + " as calibration says");
    cv::Mat rgb;
    cv::cvtColor(rgb_bgr, rgb, cv::COLOR_BGR2RGB);
    cv::Mat label, conf;
    if (!frame.label.empty()) {
      label = cv::imread((raw_dir / frame.label).string(), cv::IMREAD_UNCHANGED);
      if (label.type() != CV_16UC1 || label.size != rgb.size)
        return InvalidArgument(frame.label + ": labels must be 16-bit, the image's size");
      if (!frame.confidence.empty()) {
        conf = cv::imread((raw_dir / frame.confidence).string(), cv::IMREAD_UNCHANGED);
        if (conf.type() != CV_8UC1 || conf.size != rgb.size)
          return InvalidArgument(frame.confidence + ": confidence must be 8-bit, the image's size");
      }
    }
    const Eigen::Isometry3d T_world_camera = pose->T_world_lidar * cam.T_lidar_camera;
    // Candidates: the points in the cells the box overlaps (the volume's box,
    // or the camera's reach).
    AxisAlignedBox box = pose->candidates->Bounds();
    if (options.visibility == ImageVisibility::kCameraDepth)
      box = {T_world_camera.translation().array() - options.max_range_m,
             T_world_camera.translation().array() + options.max_range_m};
    candidate.clear();
    candidate_xyz.clear();
    for (int64_t z = int64_t(std::floor(box.min_m.z())); z <= int64_t(std::floor(box.max_m.z()));
         ++z)
      for (int64_t y = int64_t(std::floor(box.min_m.y())); y <= int64_t(std::floor(box.max_m.y()));
           ++y)
        for (int64_t x = int64_t(std::floor(box.min_m.x()));
             x <= int64_t(std::floor(box.max_m.x())); ++x)
          if (const std::vector<uint32_t>* cell = buckets.Find(x, y, z))
            for (uint32_t i : *cell) {
              candidate.push_back(i);
              candidate_xyz.push_back(world.xyz_m[i]);
            }
    visible.clear();
    if (options.visibility == ImageVisibility::kLidarVolume) {
      inside.assign(candidate.size(), 0);
      pose->volume.Classify(candidate_xyz.data(), candidate_xyz.size(), pose->T_world_lidar,
                            inside.data());
      for (size_t j = 0; j < candidate.size(); ++j)
        if (inside[j]) visible.push_back(candidate[j]);
    } else {
      // Z-buffer of the nearest projected point per pixel, then keep the
      // points no deeper than their 3 x 3 neighbourhood's nearest.
      const Eigen::Isometry3d T_camera_world = T_world_camera.inverse();
      const size_t pixels = size_t(cam.width) * size_t(cam.height);
      zbuf.assign(pixels, std::numeric_limits<float>::infinity());
      depth.resize(candidate.size());
      pixel.resize(candidate.size());
      for (size_t j = 0; j < candidate.size(); ++j) {
        pixel[j] = -1;
        const Eigen::Vector3d pc = T_camera_world * candidate_xyz[j].cast<double>();
        if (!(pc.z() > 0.05) || pc.z() > options.max_range_m) continue;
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
        if (depth[j] <= nearest + options.depth_tolerance_m + 0.01f * nearest)
          visible.push_back(candidate[j]);
      }
    }
    FusionImage image;
    image.rgb = rgb.ptr<uint8_t>();
    image.label = label.empty() ? nullptr : label.ptr<uint16_t>();
    image.label_confidence = conf.empty() ? nullptr : conf.ptr<uint8_t>();
    image.T_world_camera = T_world_camera;
    fusion.Add(image, visible);
    if (observe) observe(k, cam, T_world_camera, visible);
    s.visible += visible.size();
    ++s.images;
    interrupter.progress(double(k + 1) / double(images->size()),
                         "image " + std::to_string(k + 1) + "/" + std::to_string(images->size()));
  }
  FusedPoints fused = fusion.Finish();
  for (uint16_t v : fused.views) s.seen += v > 0;
  if (stats) *stats = s;
  return fused;
}

}  // namespace hazmap::pipeline
