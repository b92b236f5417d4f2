// Multi-view fusion of image colours and 2D label masks onto map points (the
// ship-mapping paper, II.E): per point the mean, the component-wise median and the weighted
// mean of the colours the images saw, and a weighted mode of their labels,
// with weights favouring ~2.5 m and views square to the surface.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "processing/core/camera.h"
#include "processing/core/types.h"

namespace hazmap::fusion {

struct FusionOptions {
  // w_dist = clamp((1 - |d - best| / falloff) * 0.9 + 0.1, 0, 1), d the range to the camera.
  double best_distance_m = 2.5;
  double distance_falloff_m = 5.0;
  // The ship-mapping paper combines w_dist and w_ang = |n · z_cam| linearly:
  // w = share * w_dist + (1 - share) * w_ang. Points without a normal take w_ang = 1.
  double distance_share = 0.5;
  int median_samples =
      8;  // colours kept per point (reservoir, at most 64) for the component median
  bool weight_labels_by_confidence = true;  // a mask pixel's confidence scales its vote
};

// One image as fusion sees it: 8-bit RGB, optionally a label mask (0 = none)
// and its confidence (0..255), all width × height, row-major.
struct FusionImage {
  const uint8_t* rgb = nullptr;
  const uint16_t* label = nullptr;
  const uint8_t* label_confidence = nullptr;
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();
};

struct FusedPoints {
  // 8-bit RGB per point; {0,0,0} where no image saw the point.
  std::vector<std::array<uint8_t, 3>> colour_mean, colour_median, colour_weighted;
  std::vector<uint16_t> label;          // weighted mode; 0 where no mask labelled it
  std::vector<float> label_confidence;  // the winner's share of the vote weight
  std::vector<float> label_margin;      // (winner - runner-up) / total vote weight
  std::vector<uint16_t> views;          // images whose pixel the point fell on
};

class MultiViewFusion {
 public:
  // `cloud_world` must outlive the fusion; its normals (if any) weight the views.
  MultiViewFusion(const PointCloud& cloud_world, const CameraModel& camera,
                  const FusionOptions& options);
  // `visible`: indices of the points the image's pose can see (each at most once).
  void Add(const FusionImage& image, const std::vector<uint32_t>& visible);
  FusedPoints Finish() const;
  size_t images() const { return images_; }

 private:
  static constexpr int kLabelSlots = 4;
  struct Accumulator {
    float sum[3] = {0, 0, 0}, weighted[3] = {0, 0, 0};
    float weight = 0;
    uint16_t views = 0;
    uint16_t label[kLabelSlots] = {0, 0, 0, 0};
    float vote[kLabelSlots] = {0, 0, 0, 0};
    float votes = 0;
  };
  const PointCloud& cloud_;
  CameraModel camera_;
  FusionOptions options_;
  std::vector<Accumulator> acc_;
  std::vector<uint8_t> samples_;  // median_samples × 3 per point
  size_t images_ = 0;
};

}  // namespace hazmap::fusion
