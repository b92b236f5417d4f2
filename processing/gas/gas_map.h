// Gas concentration maps from a sensor carried through the ship: compensation
// of the sensor's first-order lag, Kernel DM+V (Lilienthal et al., 2009) on a
// sparse grid around the walk with the map's walls blocking the kernel, the
// ship-mapping paper's weight map as a baseline, and hotspots with a fitted source position.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::gas {

struct LagOptions {
  double t90_s = 15.0;  // time to 90 % of a step; the time constant is T90 / ln 10
  // The readings are smoothed by a Gaussian of this σ before differentiating:
  // the inverse filter amplifies noise.
  double smoothing_sigma_s = 1.5;
};

struct LagCompensated {
  std::vector<double> value;
  double noise_gain = 1;  // σ of the output per σ of white reading noise (median)
};
// Inverts the first-order response dy/dt = (c - y) / τ: c = y + τ dy/dt of the
// smoothed readings, clamped at 0. Stamps strictly increasing.
LagCompensated CompensateLag(const std::vector<double>& stamp_s, const std::vector<double>& value,
                             const LagOptions& options);

// Robust σ of the white noise in a series of consecutive readings, from the
// second differences (which a plume's slow changes hardly move) at the
// cleaner half of the readings.
double EstimateReadingNoise(const std::vector<double>& value);

// Occupied voxels of the map: the structure that blocks gas.
class WallGrid {
 public:
  explicit WallGrid(double voxel_m = 0.1) : voxel_m_(voxel_m) {}
  void Insert(const std::vector<Eigen::Vector3f>& points_world_m);
  // Whether the segment a-b passes an occupied voxel other than those holding a
  // and b (a reading next to a wall still reaches the cells in front of it).
  bool Blocked(const Eigen::Vector3d& a_m, const Eigen::Vector3d& b_m) const;
  bool Occupied(const Eigen::Vector3d& p_m) const;
  size_t size() const { return voxels_.size(); }
  double voxel_m() const { return voxel_m_; }
  // Packed voxel keys (processing/core/voxel_key.h), for files.
  const std::unordered_set<uint64_t>& voxels() const { return voxels_; }
  void InsertVoxel(uint64_t key) { voxels_.insert(key); }

 private:
  double voxel_m_;
  std::unordered_set<uint64_t> voxels_;
};

enum class GasMethod {
  kKernelDmv,    // kernel-weighted mean and variance with confidence, walls block
  kSeedWeights,  // the ship-mapping paper's: readings above background add to the voxels around the
                 // pose
};

struct GasMapOptions {
  GasMethod method = GasMethod::kKernelDmv;
  double cell_m = 0.25;              // grid cell edge
  double kernel_sigma_m = 0.5;       // Gaussian kernel width σ
  double kernel_reach_sigmas = 3.0;  // a reading adds nothing beyond this many σ
  // Weight sum at which confidence is 1 - 1/e: α = 1 - exp(-Ω² / σ_Ω²).
  double confidence_weight = 1.0;
  bool walls_block = true;  // walls (when given) cut a reading's kernel
  // kSeedWeights: a reading "detected gas" above background + max(multiple ×
  // noise, min_excess).
  double seed_detection_noise_multiple = 8.0;
  double seed_detection_min_excess = 5.0;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

// One species' map on the cells of a sparse grid (cell key k spans
// [k, k + 1) · cell_m on each axis).
struct GasMap {
  std::string species;
  double cell_m = 0;
  // The cleanest air the walk saw: 5th percentile of the readings + 1.645 σ
  // (near a source most readings carry gas, so not the median).
  double background = 0;
  double noise = 0;  // σ of the readings' noise
  std::vector<Eigen::Vector3i> cells;
  std::vector<float> mean, variance, confidence;

  size_t size() const { return cells.size(); }
  Eigen::Vector3d Center(size_t i) const {
    return (cells[i].cast<double>().array() + 0.5) * cell_m;
  }
};

// Trilinear samples between a map's cell centres. Cells the map lacks (away
// from the walk) count as the background with variance noise² and confidence 0.
class GasMapSampler {
 public:
  explicit GasMapSampler(const GasMap& map);
  struct Sample {
    float mean = 0, variance = 0, confidence = 0;
  };
  Sample At(const Eigen::Vector3d& p_m) const;

 private:
  const GasMap& map_;
  std::unordered_map<uint64_t, uint32_t> index_;
};

// The reading-to-cell weights of one walk, shared by every species it measured.
class GasKernel {
 public:
  // positions: the inlet in the world frame at each reading. walls may be null.
  static Result<GasKernel> Build(const std::vector<Eigen::Vector3d>& positions_world_m,
                                 const WallGrid* walls, const GasMapOptions& options,
                                 const Interrupter& interrupter);
  // values: one per position; noise: their σ (EstimateReadingNoise when NaN).
  GasMap Map(const std::string& species, const std::vector<double>& values,
             double noise = std::numeric_limits<double>::quiet_NaN()) const;
  size_t pair_count() const { return pair_reading_.size(); }

 private:
  GasMapOptions options_;
  std::vector<Eigen::Vector3d> positions_;
  std::vector<Eigen::Vector3i> cells_;
  std::vector<uint32_t> first_pair_;  // CSR over cells: pairs of cell c are [first[c], first[c+1])
  std::vector<uint32_t> pair_reading_;
  std::vector<float> pair_weight_;
  std::vector<int32_t> reading_cell_;  // the cell holding each reading, -1 if none
};

struct HotspotOptions {
  // Cells above this are hot. NaN: background + relative_threshold × noise,
  // at least background + min_excess.
  double threshold = std::numeric_limits<double>::quiet_NaN();
  double relative_threshold = 8.0;
  double min_excess = 5.0;  // in the species' unit (ppm-scale sensors)
  double min_volume_m3 = 0.05;
  double min_confidence = 0.1;  // cells less sure than this are never hot
  bool fit_source = true;       // locate the source by a plume fit (else the hottest cell)
  // Candidate sources within this of the hottest cell; the fit uses the
  // readings within twice this.
  double fit_radius_m = 4.0;
  double fit_step_m = 0.1;       // candidate source spacing
  double noise_relative = 0.05;  // readings' relative error in the fit (fluctuation + gain)

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct GasHotspot {
  std::string species;
  double threshold = 0;
  double peak_value = 0;  // highest cell mean
  double mean_value = 0;
  Eigen::Vector3d peak_cell_m = Eigen::Vector3d::Zero();  // centre of the highest cell
  Eigen::Vector3d source_m = Eigen::Vector3d::Zero();     // where the gas comes from
  double source_uncertainty_m = 0;                        // RMS spread of the source's posterior
  double source_value = 0;                                // fitted concentration at the source
  Eigen::Vector3d centroid_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d lo_m = Eigen::Vector3d::Zero(), hi_m = Eigen::Vector3d::Zero();
  double volume_m3 = 0;
  uint32_t cell_count = 0;
  std::vector<uint32_t> readings;  // readings above the threshold within the fit radius
  double confidence = 0;           // in [0, 1]
};

// Connected regions (26-neighbourhood) of hot cells, hottest first.
// positions and values are the readings the map was made from.
Result<std::vector<GasHotspot>> FindHotspots(const GasMap& map,
                                             const std::vector<Eigen::Vector3d>& positions_world_m,
                                             const std::vector<double>& values,
                                             const WallGrid* walls, const HotspotOptions& options);

}  // namespace hazmap::gas
