// Refinement of each frame's pose against the map of the last frames: a
// point-to-distribution GICP (voxelised target as in VGICP) with a rejection
// rule, run frame by frame as the map moves along.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::reconstruction {

struct RefineOptions {
  double map_voxel_m = 0.25;     // target voxels: mean and covariance of the points in each
  double source_voxel_m = 0.08;  // the frame is downsampled to this before matching
  // A target distribution is matched when it holds at least this many
  // returns and 3 points (cell means, with map_cell_m). Counted in returns,
  // not cell means, so that maps of a few frames still have distributions.
  int min_points_per_voxel = 6;
  // The map holds the last this many inserted frames (0: all of them). Voxels
  // filled from many viewpoints mix the faces each one saw and pull a frame
  // back along its path; too short a window loses the overlap where the view
  // changes fast. 100 frames (10 s at 10 Hz) balances the two on the
  // simulated walks.
  int map_window_frames = 100;
  // A frame joins the map as the mean of its points in each cell of this
  // size, m (0: every point). A voxel's distribution then follows the
  // surfaces in it rather than how densely the frame sampled them: density
  // falls with range, so a voxel that mixes faces (an edge, a pipe) would
  // have its mean pulled toward the faces seen close up. Much larger cells
  // leave the 25 cm voxels too few points to fit.
  double map_cell_m = 0.10;
  // Distributions per voxel, one for each way the surfaces in it face (1 to
  // kMaxMapFaces). A plate or a pipe seen from both sides has its two faces
  // in one voxel; mixed, their mean lies between them and pulls a frame that
  // sees one face toward the other. A frame's points in a voxel face the way
  // of their plane's normal turned toward the sensor (or, off a plane, the
  // way to the sensor); a frame's point matches the distribution facing its
  // way within 90 degrees, or the voxel's one distribution where the map
  // saw only one side.
  int map_faces = 2;
  static constexpr int kMaxMapFaces = 4;
  int max_iterations = 20;           // Gauss-Newton iterations (bounded)
  double max_residual_m = 0.3;       // correspondences farther than this are ignored
  double covariance_floor_m = 0.01;  // added to every covariance's diagonal (sigma, m)
  // Rejection: fewer matched source points than this share, or a correction
  // larger than these from the initial guess, and the fit is rejected.
  double min_inlier_share = 0.3;
  double max_correction_m = 0.5;
  double max_correction_deg = 5.0;
  // Match a point to the nearest mean among its voxel and the 6 face
  // neighbours, not its own voxel only: a wider basin, for map alignment.
  bool search_neighbours = false;
  // Stop when an update moves less than this (m, and m-equivalent rad at 1 m).
  double convergence_m = 1e-5;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct RefineResult {
  Eigen::Isometry3d T_world_lidar = Eigen::Isometry3d::Identity();
  bool accepted = false;  // false: the guess is returned unchanged
  int iterations = 0;
  double inlier_share = 0;
  double rms_residual_m = 0;
};

class LocalMapRefiner {
 public:
  explicit LocalMapRefiner(const RefineOptions& options);
  ~LocalMapRefiner();
  LocalMapRefiner(LocalMapRefiner&&) noexcept;
  LocalMapRefiner& operator=(LocalMapRefiner&&) noexcept;

  // Registers `frame` (sensor frame, deskewed) to the map, starting at `guess`.
  // An empty map accepts the guess. Runs on the caller's TBB arena; the fit
  // is the same on any number of threads.
  RefineResult Refine(const PointCloud& frame, const Eigen::Isometry3d& guess) const;
  // Adds the frame at its (refined) pose to the map.
  void Insert(const PointCloud& frame, const Eigen::Isometry3d& T_world_lidar);
  size_t voxel_count() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Aligns one session's map to another's (several sessions of one ship in one
// frame): the same GICP, coarse to fine, starting at `guess`.
struct MapAlignmentOptions {
  // Correspondence limits pass by pass; a pass's target voxels are as large
  // (at least map_voxel_m).
  std::vector<double> residuals_m = {1.0, 0.5, 0.25, 0.15};
  double map_voxel_m = 0.2;
  double source_voxel_m = 0.1;
  int iterations_per_pass = 30;
  double max_correction_m = 3.0;  // from the guess, over all passes
  double max_correction_deg = 20.0;
  double min_inlier_share =
      0.3;  // of the source's voxels matched in the last pass (sessions overlap in part)
};

struct MapAlignment {
  Eigen::Isometry3d T_target_source = Eigen::Isometry3d::Identity();
  double inlier_share = 0;
  double rms_residual_m = 0;
  int iterations = 0;
};

// FAILED_PRECONDITION when the maps do not overlap well enough or the fit
// moves farther from the guess than allowed.
Result<MapAlignment> AlignMaps(const PointCloud& source, const PointCloud& target,
                               const Eigen::Isometry3d& guess,
                               const MapAlignmentOptions& options = {});

}  // namespace hazmap::reconstruction
