#include "processing/fusion/fusion.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

namespace hazmap::fusion {
namespace {

// A deterministic hash for the reservoir's choices.
uint64_t Mix(uint64_t x) {
  x ^= x >> 33;
  x *= 0xff51afd7ed558ccdULL;
  x ^= x >> 33;
  x *= 0xc4ceb9fe1a85ec53ULL;
  return x ^ (x >> 33);
}

uint8_t ToByte(double v) { return uint8_t(std::clamp(std::lround(v), 0L, 255L)); }

}  // namespace

MultiViewFusion::MultiViewFusion(const PointCloud& cloud, const CameraModel& camera,
                                 const FusionOptions& options)
    : cloud_(cloud), camera_(camera), options_(options), acc_(cloud.size()) {
  options_.median_samples = std::clamp(options.median_samples, 1, 64);
  samples_.resize(cloud.size() * size_t(options_.median_samples) * 3);
}

void MultiViewFusion::Add(const FusionImage& image, const std::vector<uint32_t>& visible) {
  const Eigen::Isometry3d T_camera_world = image.T_world_camera.inverse();
  const Eigen::Vector3d z_cam = image.T_world_camera.linear().col(2);
  const Eigen::Vector3d origin = image.T_world_camera.translation();
  const int k_samples = options_.median_samples;
  const uint64_t view_id = images_;
  tbb::parallel_for(tbb::blocked_range<size_t>(0, visible.size(), 4096), [&](const auto& r) {
    for (size_t j = r.begin(); j < r.end(); ++j) {
      const uint32_t i = visible[j];
      const Eigen::Vector3d p = cloud_.xyz_m[i].cast<double>();
      const std::optional<Eigen::Vector2d> uv = camera_.Project(T_camera_world * p);
      if (!uv) continue;
      const int u = int(std::lround(uv->x())), v = int(std::lround(uv->y()));
      if (u < 0 || v < 0 || u >= camera_.width || v >= camera_.height) continue;
      const size_t px = size_t(v) * size_t(camera_.width) + size_t(u);
      const double d = (p - origin).norm();
      const double w_dist = std::clamp(
          (1.0 - std::abs(d - options_.best_distance_m) / options_.distance_falloff_m) * 0.9 + 0.1,
          0.0, 1.0);
      const double w_ang =
          cloud_.has_normal() ? std::abs(double(cloud_.normal[i].cast<double>().dot(z_cam))) : 1.0;
      const double w = options_.distance_share * w_dist + (1.0 - options_.distance_share) * w_ang;
      Accumulator& a = acc_[i];
      const uint8_t* rgb = image.rgb + 3 * px;
      for (int c = 0; c < 3; ++c) {
        a.sum[c] += rgb[c];
        a.weighted[c] += float(w) * rgb[c];
      }
      a.weight += float(w);
      // Reservoir of colours for the median: slot s of the first k, then
      // replace a random slot with probability k / n.
      const uint32_t n = ++a.views;
      uint8_t* slots = samples_.data() + size_t(i) * size_t(k_samples) * 3;
      int slot = -1;
      if (n <= uint32_t(k_samples)) {
        slot = int(n - 1);
      } else {
        const uint64_t h = Mix((uint64_t(i) << 20) ^ view_id);
        if (h % n < uint64_t(k_samples)) slot = int(h % uint64_t(k_samples));
      }
      if (slot >= 0)
        for (int c = 0; c < 3; ++c) slots[3 * slot + c] = rgb[c];
      if (!image.label || image.label[px] == 0) continue;
      const uint16_t cls = image.label[px];
      const float vote = float(w) * (options_.weight_labels_by_confidence && image.label_confidence
                                         ? float(image.label_confidence[px]) / 255.f
                                         : 1.f);
      a.votes += vote;
      // Weighted Space-Saving over a few slots: a class not held replaces the
      // weakest slot and inherits its weight (an over-estimate bound).
      int at = -1, weakest = 0;
      for (int s = 0; s < kLabelSlots; ++s) {
        if (a.label[s] == cls) at = s;
        if (a.vote[s] < a.vote[weakest]) weakest = s;
      }
      if (at < 0) {
        at = weakest;
        a.label[at] = cls;
      }
      a.vote[at] += vote;
    }
  });
  ++images_;
}

FusedPoints MultiViewFusion::Finish() const {
  const size_t n = acc_.size();
  const int k_samples = options_.median_samples;
  FusedPoints f;
  f.colour_mean.resize(n);
  f.colour_median.resize(n);
  f.colour_weighted.resize(n);
  f.label.resize(n);
  f.label_confidence.resize(n);
  f.label_margin.resize(n);
  f.views.resize(n);
  tbb::parallel_for(size_t(0), n, [&](size_t i) {
    const Accumulator& a = acc_[i];
    f.views[i] = a.views;
    if (a.views > 0) {
      const int kept = std::min<int>(a.views, k_samples);
      const uint8_t* slots = samples_.data() + i * size_t(k_samples) * 3;
      for (int c = 0; c < 3; ++c) {
        f.colour_mean[i][c] = ToByte(a.sum[c] / float(a.views));
        f.colour_weighted[i][c] =
            ToByte(a.weight > 0 ? a.weighted[c] / a.weight : a.sum[c] / float(a.views));
        uint8_t v[64];
        for (int s = 0; s < kept; ++s) v[s] = slots[3 * s + c];
        std::nth_element(v, v + kept / 2, v + kept);
        f.colour_median[i][c] = v[kept / 2];
      }
    }
    if (a.votes > 0) {
      int best = 0, second = -1;
      for (int s = 1; s < kLabelSlots; ++s)
        if (a.vote[s] > a.vote[best]) best = s;
      for (int s = 0; s < kLabelSlots; ++s)
        if (s != best && (second < 0 || a.vote[s] > a.vote[second])) second = s;
      f.label[i] = a.label[best];
      const float runner = second >= 0 && a.label[second] ? a.vote[second] : 0.f;
      f.label_confidence[i] = std::min(1.f, a.vote[best] / a.votes);
      f.label_margin[i] = std::clamp((a.vote[best] - runner) / a.votes, 0.f, 1.f);
    }
  });
  return f;
}

}  // namespace hazmap::fusion
