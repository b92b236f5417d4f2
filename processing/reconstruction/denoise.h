// Denoising of an accumulated cloud by density gradients (the ship-mapping
// paper, II.D). Multi-threaded with TBB (the caller's task arena chooses the
// thread count) and deterministic.
#pragma once

#include <cstdint>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::reconstruction {

struct DenoiseOptions {
  double outer_voxel_m = 0.5;   // the unit of work and of density normalisation
  double inner_voxel_m = 0.01;  // density cells: the unit of the kernel and of the density
  int gaussian_window = 13;     // smoothing kernel width, cells (odd; at most 14 sigma)
  double gaussian_sigma_cells = 2.0;
  // A point stops once the smoothed density of raw returns where it is reaches
  // this, pts/cm^3 (the ship-mapping paper's threshold), or where the density stops rising
  // along its path (it sits on the surface's ridge). Densities count each point
  // with its PointCloud::count (returns merged by accumulation), 1 without.
  double target_density_pts_cm3 = 0.4;
  // Step along the gradient: step_scale_m / (density normalised by the outer
  // voxel's peak), at most max_step_m.
  double step_scale_m = 0.001;
  double max_step_m = 0.004;
  int max_iterations = 25;
  // A point never moves farther than this from where it was, m. Longer moves
  // more often reach another surface than their own: on the `small` maps,
  // 0.06 lost 0.18-0.25 points more completeness than 0.02, for the same
  // surface error.
  double max_shift_m = 0.02;
  // Move points only where the density is a ridge (a surface), and only
  // across it, along the ridge's normal from the density's curvature; leave
  // edges and corners as they are. The ship-mapping paper warns of clumping: the gradient
  // along a surface only follows uneven sampling. false: the ship-mapping paper's plain
  // gradient everywhere.
  bool across_surface_only = true;
  // A ridge: the density's curvature across it is more than this many times
  // its largest curvature along it (with across_surface_only). Lower values
  // take curved and thin parts for ridges too and flatten them (at 2 the
  // simulated maps lose about twice the completeness they lose at 4).
  double ridge_ratio = 4.0;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct DenoiseStats {
  uint64_t points = 0, moved = 0;
  uint64_t outer_voxels = 0;
  double mean_shift_m = 0;
};

// Nudges every point of `cloud` along the gradient of the smoothed density
// until it reaches a dense region. The density (with its gradient and
// curvature) is the Gaussian-smoothed count of returns, summed over every
// point within the window whatever its outer voxel, so outer-voxel borders
// leave no seams; it is evaluated at the points only. Along a path the
// density is the second-order model of its logarithm at the start.
Result<DenoiseStats> DenoiseByDensityGradient(PointCloud& cloud, const DenoiseOptions& options,
                                              const Interrupter& interrupter = {});

}  // namespace hazmap::reconstruction
