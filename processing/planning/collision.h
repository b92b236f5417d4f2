// Collision checks of a moving machine against the map (the unloader paper's
// safety warnings): the distance from the machine's envelope to the nearest
// structure at every timestamped pose, and early warnings where the
// clearance will fall below a safe distance within a look-ahead horizon.
// Poses may come from a dynamic frame chain: fixed frame -> joints -> tool.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::planning {

struct StructureDistanceOptions {
  double voxel_m = 0.05;  // map points are kept as occupied voxels of this size
  // Farther structure is reported as this far; the search stops there, so
  // it bounds a query's cost in open space.
  double max_distance_m = 2.5;
  // Voxels with fewer map points are left out: stray returns (mixed pixels
  // off edges, outliers the filters kept, the noise the denoiser leaves at
  // edges) are sparse; a surface crossing a voxel holds ~10 points at the
  // map's 1.5 cm spacing (BENCHMARKS, "Collision warnings").
  int min_points_per_voxel = 6;
  // Voxels beside a denser one are left out too unless they hold this share
  // of its points: the range noise's tails off a densely seen surface gather
  // more than min_points_per_voxel in the voxels next to it, and the sharper
  // maps of the windowed refinement put false alarms at 5.4 % without this,
  // 2.5 % with it (1,260 passes, small preset).
  double min_share_of_densest_neighbour = 0.5;
};

// The distance to the nearest map structure: the map points' centroid in
// each occupied voxel (on the surface, to its noise of ~1-2 cm), bucketed in
// blocks of 8^3 voxels and searched in growing shells of blocks. Immutable
// after construction; safe from many threads.
class StructureDistance {
 public:
  StructureDistance(const PointCloud& points_world, const StructureDistanceOptions& options);
  // Distance from p to the nearest voxel centroid; max_distance_m when none
  // is nearer.
  double Distance(const Eigen::Vector3d& p_m, Eigen::Vector3d* nearest_m = nullptr) const;
  uint64_t voxels() const { return voxels_; }
  const StructureDistanceOptions& options() const { return options_; }

 private:
  StructureDistanceOptions options_;
  double block_m_;
  std::unordered_map<uint64_t, std::vector<Eigen::Vector3f>> blocks_;  // voxel centroids
  uint64_t voxels_ = 0;
};

// The machine's volume in its own frame: a sphere at the origin, a capsule
// along +x from the origin, or a box centred at the origin.
struct Envelope {
  enum class Shape { kSphere, kCapsule, kBox };
  Shape shape = Shape::kSphere;
  double radius_m = 0.3;                                     // sphere, capsule
  double length_m = 0;                                       // capsule: segment along +x
  Eigen::Vector3d half_extents_m = Eigen::Vector3d::Zero();  // box
};
// Spheres (centre in the machine frame, radius) covering the envelope; its
// clearance is the least of theirs, conservative by at most a few centimetres
// for capsules and by the sphere cover's bulge for boxes.
Result<std::vector<std::pair<Eigen::Vector3d, double>>> EnvelopeSpheres(const Envelope& envelope);

struct PoseSample {
  double t_s = 0;
  Eigen::Isometry3d T_world_machine = Eigen::Isometry3d::Identity();
};

// One link of a frame chain: the child's pose in its parent's frame over
// time (one sample = fixed; between samples linear / slerp).
struct FrameLink {
  std::string name;
  std::vector<StampedPose> T_parent_child;
};
// The last link's frame in the world (the first link's parent) at each time.
Result<std::vector<PoseSample>> ComposeFrameChain(std::span<const FrameLink> chain,
                                                  std::span<const double> times_s);

struct CollisionOptions {
  double safe_distance_m = 0.5;  // clearance below this is a breach
  double horizon_s = 3.0;        // warn this long before a breach

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct SampleClearance {
  double t_s = 0;
  double clearance_m = 0;  // envelope to structure; <= 0 is contact
  Eigen::Vector3d nearest_m = Eigen::Vector3d::Zero();
};

// One approach closer than the safe distance: when it was first foreseen
// within the horizon, when it happens, and whether it touches.
struct CollisionWarning {
  double warn_s = 0;
  double breach_s = 0;
  double lead_s = 0;                // breach_s - warn_s
  double contact_s = std::nan("");  // first sample at <= 0 clearance in it, if any
  double min_clearance_m = 0;
  size_t first_sample = 0, last_sample = 0;  // of the breach
};

struct TrajectoryCheck {
  std::vector<SampleClearance> samples;
  std::vector<CollisionWarning> warnings;
  double min_clearance_m = INFINITY;
  size_t min_sample = 0;
  bool clear = true;  // no breach anywhere
};

// INVALID_ARGUMENT for bad options, an empty trajectory, or times not increasing.
Result<TrajectoryCheck> CheckTrajectory(const StructureDistance& field, const Envelope& envelope,
                                        std::span<const PoseSample> trajectory,
                                        const CollisionOptions& options);

}  // namespace hazmap::planning
