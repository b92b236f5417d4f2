#include "pipeline/evidence.h"

#include <algorithm>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <unordered_map>

#include "pipeline/visible_points.h"

namespace hazmap::pipeline {

Result<std::vector<std::vector<fusion::ImageEvidence>>> CollectEvidence(
    const std::filesystem::path& raw_dir, const SessionCameras& cameras,
    const fusion::LabelMap& map, const std::vector<std::vector<uint32_t>>& selections,
    const EvidenceOptions& options, const Interrupter& interrupter) {
  std::vector<std::vector<fusion::ImageEvidence>> out(selections.size());
  if (map.views_per_voxel == 0) return out;  // fusion recorded no views
  const size_t K = size_t(map.views_per_voxel);
  // Per selection, the images that list most of its voxels among their best views.
  struct Pick {
    size_t selection;
    int32_t image;
    uint32_t voxels;
  };
  std::vector<Pick> picks;
  for (size_t s = 0; s < selections.size(); ++s) {
    std::unordered_map<int32_t, uint32_t> count;
    for (uint32_t v : selections[s]) {
      if (v >= map.voxels.size()) return InvalidArgument("voxel index out of range");
      for (size_t k = 0; k < K; ++k)
        if (const int32_t img = map.views[size_t(v) * K + k];
            img >= 0 && size_t(img) < cameras.frames.size())
          ++count[img];
    }
    std::vector<std::pair<uint32_t, int32_t>> ranked;
    for (const auto& [img, n] : count) ranked.push_back({n, img});
    std::sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    ranked.resize(std::min(ranked.size(), options.max_images));
    for (const auto& [n, img] : ranked) picks.push_back({s, img, n});
  }
  // One mask read per image.
  std::stable_sort(picks.begin(), picks.end(),
                   [](const Pick& a, const Pick& b) { return a.image < b.image; });
  const CameraModel& cam = cameras.camera;
  cv::Mat label, conf;
  int32_t loaded = -1;
  for (size_t p = 0; p < picks.size(); ++p) {
    const Pick& pick = picks[p];
    if (interrupter.cancelled()) return Cancelled("evidence cancelled");
    const ingest::CameraFrame& frame = cameras.frames[size_t(pick.image)];
    if (loaded != pick.image) {
      label = conf = cv::Mat();
      if (!frame.label.empty())
        label = cv::imread((raw_dir / frame.label).string(), cv::IMREAD_UNCHANGED);
      if (!frame.confidence.empty())
        conf = cv::imread((raw_dir / frame.confidence).string(), cv::IMREAD_UNCHANGED);
      if (!label.empty() &&
          (label.type() != CV_16UC1 || label.cols != cam.width || label.rows != cam.height))
        return InvalidArgument(frame.label + ": labels must be 16-bit, the image's size");
      if (!conf.empty() &&
          (conf.type() != CV_8UC1 || conf.cols != cam.width || conf.rows != cam.height))
        conf = cv::Mat();
      loaded = pick.image;
      interrupter.progress(double(p) / double(picks.size()), "evidence: " + frame.image);
    }
    const Eigen::Isometry3d T_camera_world = cameras.T_world_camera[size_t(pick.image)].inverse();
    fusion::ImageEvidence e;
    e.image = pick.image;
    e.image_path = frame.image;
    e.stamp_s = frame.stamp_s;
    e.voxels = pick.voxels;
    e.u_min = cam.width, e.v_min = cam.height, e.u_max = -1, e.v_max = -1;
    std::map<uint16_t, std::pair<uint32_t, double>> votes;  // pixels, confidence sum
    uint32_t projected = 0;
    for (uint32_t v : selections[pick.selection]) {
      bool listed = false;
      for (size_t k = 0; k < K; ++k) listed |= map.views[size_t(v) * K + k] == pick.image;
      if (!listed) continue;
      const Eigen::Vector3d pc = T_camera_world * map.Center(map.voxels[v]);
      if (!(pc.z() > 0.05)) continue;
      const std::optional<Eigen::Vector2d> uv = cam.Project(pc);
      if (!uv) continue;
      const int u = int(std::lround(uv->x())), vv = int(std::lround(uv->y()));
      if (u < 0 || vv < 0 || u >= cam.width || vv >= cam.height) continue;
      ++projected;
      e.u_min = std::min(e.u_min, u), e.v_min = std::min(e.v_min, vv);
      e.u_max = std::max(e.u_max, u), e.v_max = std::max(e.v_max, vv);
      if (!label.empty()) {
        auto& [pixels, conf_sum] = votes[label.at<uint16_t>(vv, u)];
        ++pixels;
        conf_sum += conf.empty() ? 1.0 : conf.at<uint8_t>(vv, u) / 255.0;
      }
    }
    if (projected == 0) continue;
    uint32_t best = 0;
    for (const auto& [l, vote] : votes)
      if (vote.first > best) {
        best = vote.first;
        e.mask_label = l;
        e.mask_confidence = e.mask_label == 0 ? 0.f : float(vote.second / double(vote.first));
      }
    e.mask_share = float(best) / float(projected);
    out[pick.selection].push_back(e);
  }
  for (std::vector<fusion::ImageEvidence>& list : out)
    std::sort(list.begin(), list.end(),
              [](const fusion::ImageEvidence& a, const fusion::ImageEvidence& b) {
                return a.voxels != b.voxels ? a.voxels > b.voxels : a.image < b.image;
              });
  return out;
}

}  // namespace hazmap::pipeline
