// Metrics that score hazmap's products against ground truth. Pure functions;
// `evaluate.h` loads maps and truth and calls them.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <optional>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"
#include "sim/scene.h"

namespace hazmap::eval {

struct SurfaceError {
  double rms_m = 0, p95_m = 0, mean_m = 0;
  uint64_t points = 0;  // points scored (after subsampling)
};
// Distance of each point to the nearest true surface (capped at cap_m, which
// also counts points with no surface nearer). At most max_points points are
// scored, taken at an even stride. Multi-threaded; deterministic.
SurfaceError SurfaceErrorOf(const sim::Scene& scene, const std::vector<Eigen::Vector3f>& points,
                            double cap_m = 1.0, uint64_t max_points = 2'000'000);

// Median distance from every stride-th point to its nearest other point (the
// spacing of points along surfaces; clumping shrinks it).
double MedianNearestNeighbour(const std::vector<Eigen::Vector3f>& points, size_t stride = 50,
                              double max_m = 0.2);

// Share of truth samples (true observed surface) with a map point within radius_m.
double Completeness(const std::vector<Eigen::Vector3f>& truth_samples,
                    const std::vector<Eigen::Vector3f>& map_points, double radius_m = 0.02);

struct TrajectoryError {
  double rmse_m = 0, max_m = 0;
  size_t matched = 0;
};
// Absolute trajectory error: poses matched by stamp (|dt| <= max_dt_s), the
// estimate aligned to the truth by the least-squares rigid transform (Umeyama,
// no scale), RMS and max of the position residuals.
Result<TrajectoryError> AbsoluteTrajectoryError(const std::vector<StampedPose>& truth,
                                                const std::vector<StampedPose>& estimate,
                                                double max_dt_s = 0.005);

// Per-class intersection over union from (truth, predicted) label pairs.
// Class 0 in the truth is ignored (no ground truth there); a predicted 0 is a miss.
class LabelConfusion {
 public:
  void Add(uint16_t truth, uint16_t predicted, uint64_t count = 1);
  // IoU of every class present in the truth or the predictions.
  std::map<uint16_t, double> PerClassIou() const;
  bool InTruth(uint16_t c) const { return tp_.count(c) || fn_.count(c); }
  // Mean over classes present in the truth; nullopt when there are none.
  std::optional<double> MeanIou() const;

 private:
  std::map<uint16_t, uint64_t> tp_, fp_, fn_;
};

// The true primitive a map point shows the cameras: the nearest surface
// within tolerance_m, except where plates stack (a deckhead lining under a
// deck, coating on a bulkhead) and the nearest face is an internal one that
// no camera sees; there the exterior face found by casting at the point from
// both sides along its normal. A zero normal: the nearest. nullopt: no
// surface within tolerance_m.
std::optional<uint32_t> ShownPrimitive(const sim::Scene& scene, const Eigen::Vector3d& p_m,
                                       const Eigen::Vector3f& normal, double tolerance_m);

// 8-bit sRGB of a linear albedo, as the simulator's camera encodes it unlit.
Eigen::Vector3f SrgbOfAlbedo(const Eigen::Vector3f& albedo);

// Mean absolute colour error per channel, 0..255 scale.
double MeanAbsColorError(const std::vector<Eigen::Vector3f>& truth_rgb,
                         const std::vector<Eigen::Vector3f>& map_rgb);

struct DetectionScore {
  double median_error_m = 0;  // true source -> nearest detection
  double precision = 0;       // detections within match radius of a source
  double recall = 0;          // sources with a detection within the radius
};
// Sources vs detected peaks (e.g. gas hotspots). Empty detections give error
// +inf and zero precision and recall.
DetectionScore ScoreDetections(const std::vector<Eigen::Vector3d>& sources,
                               const std::vector<Eigen::Vector3d>& detections,
                               double match_radius_m = 1.0);

struct PrecisionRecall {
  double precision = 0, recall = 0;
};
// Predicted vs true per-item flags of equal length.
PrecisionRecall ScoreFlags(const std::vector<bool>& truth, const std::vector<bool>& predicted);

}  // namespace hazmap::eval
