#include "bench/fusion_bench.h"

#include <opencv2/imgcodecs.hpp>

#include "eval/metrics.h"
#include "ingest/session.h"
#include "pipeline/image_fusion.h"
#include "pipeline/process_session.h"
#include "sim/truth.h"
#include "storage/point_grid.h"

namespace hazmap::bench {

using nlohmann::json;

Result<json> RunFusionBench(const FusionBenchOptions& o, const Progress& say) {
  if (o.sessions.size() != o.maps.size() || o.sessions.empty())
    return InvalidArgument("fusion bench: give as many --map as --session (at least one)");
  json per_session = json::array();
  std::vector<double> miou_masks, miou_fused, err_mean, err_median, err_weighted, seconds;
  for (size_t k = 0; k < o.sessions.size(); ++k) {
    say("session " + o.sessions[k].string());
    Result<ingest::SessionInfo> info =
        ingest::ValidateSessionDir(o.sessions[k], {.known_sha256 = {}, .verify_checksums = false});
    if (!info.ok()) return info.status();
    std::vector<storage::FrameRecord> frames;
    for (size_t i = 0; i < info->frame_paths.size(); ++i)
      frames.push_back({uint32_t(i), info->frame_paths[i], info->trajectory[i]});
    Result<std::shared_ptr<const storage::PointGrid>> grid =
        storage::PointGrid::Open(o.maps[k] / pipeline::kPointsGrid);
    if (!grid.ok()) return grid.status();
    const PointCloud world = (*grid)->ReadAll();
    if (world.normal.size() != world.size())
      return InvalidArgument(o.maps[k].string() +
                             ": the map has no normals (re-run hazmap process)");
    HAZMAP_ASSIGN_OR_RETURN(sim::Truth truth, sim::LoadTruth(o.sessions[k]));

    const Clock::time_point t0 = Clock::now();
    pipeline::ImageFusionStats stats;
    HAZMAP_ASSIGN_OR_RETURN(pipeline::SessionPoses poses,
                            pipeline::LoadSessionPoses(o.sessions[k], frames, o.maps[k]));
    HAZMAP_ASSIGN_OR_RETURN(pipeline::SessionCameras cameras, pipeline::LoadSessionCameras(poses));
    Result<fusion::FusedPoints> fused =
        pipeline::FuseSessionImages(poses, cameras, world, o.fusion, {}, &stats);
    if (!fused.ok()) return fused.status();
    const double secs = Seconds(t0);
    seconds.push_back(secs);

    // Truth per point: the class and albedo of the nearest surface.
    eval::LabelConfusion fused_conf;
    std::vector<Eigen::Vector3f> truth_rgb, mean_rgb, median_rgb, weighted_rgb;
    uint64_t scored = 0;
    for (size_t i = 0; i < world.size(); ++i) {
      const Eigen::Vector3d p = world.xyz_m[i].cast<double>();
      const std::optional<uint32_t> shown =
          eval::ShownPrimitive(truth.scene, p, world.normal[i], o.surface_tolerance_m);
      if (!shown) continue;
      ++scored;
      const sim::Primitive& prim = truth.scene.primitives[*shown];
      if (fused->views[i] == 0) continue;  // no image saw it: not the fusion's to score
      fused_conf.Add(prim.class_id, fused->label[i]);
      truth_rgb.push_back(eval::SrgbOfAlbedo(truth.scene.ColorAt(*shown, p)));
      const auto f = [](const std::array<uint8_t, 3>& c) {
        return Eigen::Vector3f(c[0], c[1], c[2]);
      };
      mean_rgb.push_back(f(fused->colour_mean[i]));
      median_rgb.push_back(f(fused->colour_median[i]));
      weighted_rgb.push_back(f(fused->colour_weighted[i]));
    }
    // The masks against the true class images, over the same images.
    eval::LabelConfusion mask_conf;
    for (const std::string& name : truth.label_images) {
      const cv::Mat t =
          cv::imread((o.sessions[k] / "truth/labels" / name).string(), cv::IMREAD_UNCHANGED);
      const cv::Mat m =
          cv::imread((o.sessions[k] / "labels" / name).string(), cv::IMREAD_UNCHANGED);
      if (t.empty() || m.empty() || t.type() != CV_16UC1 || m.type() != CV_16UC1)
        return InvalidArgument("labels/" + name + ": missing or not 16-bit");
      for (int v = 0; v < t.rows; ++v)
        for (int u = 0; u < t.cols; ++u) mask_conf.Add(t.at<uint16_t>(v, u), m.at<uint16_t>(v, u));
    }
    const double mm = mask_conf.MeanIou().value_or(0), mf = fused_conf.MeanIou().value_or(0);
    json per_class = json::object();
    const std::map<uint16_t, double> im = mask_conf.PerClassIou(), ifu = fused_conf.PerClassIou();
    for (const auto& [c, iou] : ifu)
      if (fused_conf.InTruth(c) && c > 0 && c < sim::kClassCount)
        per_class[sim::Classes()[c - 1].name] = {{"fused", iou},
                                                 {"masks", im.count(c) ? im.at(c) : 0.0}};
    miou_masks.push_back(mm);
    miou_fused.push_back(mf);
    err_mean.push_back(eval::MeanAbsColorError(truth_rgb, mean_rgb));
    err_median.push_back(eval::MeanAbsColorError(truth_rgb, median_rgb));
    err_weighted.push_back(eval::MeanAbsColorError(truth_rgb, weighted_rgb));
    per_session.push_back({{"session", o.sessions[k].string()},
                           {"map_points", world.size()},
                           {"points_on_surfaces", scored},
                           {"points_seen", stats.seen},
                           {"images", stats.images},
                           {"visible_pairs", stats.visible},
                           {"seconds", secs},
                           {"miou_masks", mm},
                           {"miou_fused", mf},
                           {"iou_per_class", per_class},
                           {"colour_error_mean", err_mean.back()},
                           {"colour_error_median", err_median.back()},
                           {"colour_error_weighted", err_weighted.back()}});
  }
  return json{{"sessions", per_session},
              {"median",
               {{"miou_masks", Median(miou_masks)},
                {"miou_fused", Median(miou_fused)},
                {"colour_error_mean", Median(err_mean)},
                {"colour_error_median", Median(err_median)},
                {"colour_error_weighted", Median(err_weighted)},
                {"seconds", Median(seconds)}}}};
}

}  // namespace hazmap::bench
