#include "processing/planning/collision.h"

#include <algorithm>
#include <string>

#include "processing/core/trajectory.h"
#include "processing/core/voxel_key.h"

namespace hazmap::planning {
namespace {

constexpr int kBlockVoxels = 8;

int64_t Floor(double v) { return int64_t(std::floor(v)); }

}  // namespace

StructureDistance::StructureDistance(const PointCloud& points, const StructureDistanceOptions& o)
    : options_(o), block_m_(o.voxel_m * kBlockVoxels) {
  struct Sum {
    Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
    uint32_t n = 0;
  };
  std::unordered_map<uint64_t, Sum> voxels;
  for (const Eigen::Vector3f& p : points.xyz_m) {
    if (!p.allFinite()) continue;
    const int64_t vx = Floor(p.x() / o.voxel_m), vy = Floor(p.y() / o.voxel_m),
                  vz = Floor(p.z() / o.voxel_m);
    if (!InVoxelKeyRange(vx) || !InVoxelKeyRange(vy) || !InVoxelKeyRange(vz)) continue;
    Sum& s = voxels[PackVoxelKey(vx, vy, vz)];
    s.xyz += p.cast<double>();
    ++s.n;
  }
  for (const auto& [key, s] : voxels) {
    if (s.n < uint32_t(std::max(1, o.min_points_per_voxel))) continue;
    int64_t vx, vy, vz;
    UnpackVoxelKey(key, &vx, &vy, &vz);
    if (o.min_share_of_densest_neighbour > 0) {
      uint32_t densest = 0;
      for (int64_t dz = -1; dz <= 1; ++dz)
        for (int64_t dy = -1; dy <= 1; ++dy)
          for (int64_t dx = -1; dx <= 1; ++dx) {
            const auto it = voxels.find(PackVoxelKey(vx + dx, vy + dy, vz + dz));
            if (it != voxels.end()) densest = std::max(densest, it->second.n);
          }
      if (double(s.n) < o.min_share_of_densest_neighbour * double(densest)) continue;
    }
    blocks_[PackVoxelKey(vx >> 3, vy >> 3, vz >> 3)].push_back((s.xyz / s.n).cast<float>());
    ++voxels_;
  }
}

double StructureDistance::Distance(const Eigen::Vector3d& p, Eigen::Vector3d* nearest) const {
  const int64_t bx = Floor(p.x() / block_m_), by = Floor(p.y() / block_m_),
                bz = Floor(p.z() / block_m_);
  const int rings = int(std::ceil(options_.max_distance_m / block_m_)) + 1;
  double best2 = INFINITY;
  Eigen::Vector3f best_at = Eigen::Vector3f::Zero();
  const Eigen::Vector3f pf = p.cast<float>();
  for (int r = 0; r <= rings; ++r) {
    // Every block of Chebyshev ring r is at least (r - 1) blocks away.
    const double bound = std::max(0, r - 1) * block_m_;
    if (bound * bound > best2) break;
    // The shell's blocks only: whole faces at dz = +-r, the ring between.
    for (int64_t dz = -r; dz <= r; ++dz) {
      const bool face = std::abs(dz) == r;
      for (int64_t dy = -r; dy <= r; ++dy) {
        const bool edge = face || std::abs(dy) == r;
        for (int64_t dx = -r; dx <= r; dx += edge ? 1 : std::max<int64_t>(1, 2 * r)) {
          if (!InVoxelKeyRange(bx + dx) || !InVoxelKeyRange(by + dy) || !InVoxelKeyRange(bz + dz))
            continue;
          const auto it = blocks_.find(PackVoxelKey(bx + dx, by + dy, bz + dz));
          if (it == blocks_.end()) continue;
          for (const Eigen::Vector3f& c : it->second) {
            const double d2 = double((c - pf).squaredNorm());
            if (d2 < best2) {
              best2 = d2;
              best_at = c;
            }
          }
        }
      }
    }
  }
  if (!std::isfinite(best2)) return options_.max_distance_m;
  if (nearest) *nearest = best_at.cast<double>();
  return std::min(options_.max_distance_m, std::sqrt(best2));
}

Result<std::vector<std::pair<Eigen::Vector3d, double>>> EnvelopeSpheres(const Envelope& e) {
  std::vector<std::pair<Eigen::Vector3d, double>> out;
  switch (e.shape) {
    case Envelope::Shape::kSphere:
      if (!(e.radius_m > 0)) return InvalidArgument("envelope: a sphere needs radius_m > 0");
      out.emplace_back(Eigen::Vector3d::Zero(), e.radius_m);
      break;
    case Envelope::Shape::kCapsule: {
      if (!(e.radius_m > 0) || !(e.length_m >= 0))
        return InvalidArgument("envelope: a capsule needs radius_m > 0 and length_m >= 0");
      // Spheres every radius/2 along the segment: the cover's bulge is
      // sqrt(r^2 + (r/4)^2) - r, 3 % of r.
      const int n = std::max(1, int(std::ceil(e.length_m / (0.5 * e.radius_m))));
      const double step = e.length_m / n,
                   r = std::sqrt(e.radius_m * e.radius_m + 0.25 * step * step);
      for (int i = 0; i <= n; ++i) out.emplace_back(Eigen::Vector3d(i * step, 0, 0), r);
      break;
    }
    case Envelope::Shape::kBox: {
      const Eigen::Vector3d h = e.half_extents_m;
      if (!(h.minCoeff() > 0)) return InvalidArgument("envelope: a box needs half_extents_m > 0");
      // Cubes of side min(shortest edge, 0.25 m), each in its circumscribed sphere.
      const double side = std::min(2 * h.minCoeff(), 0.25);
      Eigen::Vector3i n;
      for (int a = 0; a < 3; ++a) n[a] = std::max(1, int(std::ceil(2 * h[a] / side)));
      const Eigen::Vector3d cell(2 * h.x() / n.x(), 2 * h.y() / n.y(), 2 * h.z() / n.z());
      const double r = 0.5 * cell.norm();
      for (int z = 0; z < n.z(); ++z)
        for (int y = 0; y < n.y(); ++y)
          for (int x = 0; x < n.x(); ++x) {
            // Only the outer layer: inner spheres are never the nearest.
            if (x > 0 && y > 0 && z > 0 && x < n.x() - 1 && y < n.y() - 1 && z < n.z() - 1)
              continue;
            out.emplace_back(-h + cell.cwiseProduct(Eigen::Vector3d(x + 0.5, y + 0.5, z + 0.5)), r);
          }
      break;
    }
  }
  return out;
}

Result<std::vector<PoseSample>> ComposeFrameChain(std::span<const FrameLink> chain,
                                                  std::span<const double> times_s) {
  if (chain.empty()) return InvalidArgument("frame chain: no links");
  std::vector<TrajectoryInterpolator> links;
  for (const FrameLink& l : chain) {
    if (l.T_parent_child.empty())
      return InvalidArgument("frame chain: link '" + l.name + "' has no pose");
    for (size_t i = 1; i < l.T_parent_child.size(); ++i)
      if (!(l.T_parent_child[i].stamp_s > l.T_parent_child[i - 1].stamp_s))
        return InvalidArgument("frame chain: link '" + l.name +
                               "' has stamps that do not increase at sample " + std::to_string(i));
    links.emplace_back(l.T_parent_child);
  }
  std::vector<PoseSample> out;
  out.reserve(times_s.size());
  for (double t : times_s) {
    PoseSample s;
    s.t_s = t;
    for (size_t k = 0; k < links.size(); ++k) {
      // A fixed link (one sample) holds at every time.
      const Eigen::Isometry3d T = chain[k].T_parent_child.size() == 1
                                      ? chain[k].T_parent_child[0].T_world_lidar
                                      : links[k].At(t);
      s.T_world_machine = s.T_world_machine * T;
    }
    out.push_back(s);
  }
  return out;
}

Status CollisionOptions::Validate() const {
  const CollisionOptions& o = *this;
  if (!(o.safe_distance_m >= 0) || !(o.horizon_s >= 0))
    return InvalidArgument("check trajectory: safe_distance_m and horizon_s must be >= 0");
  return Status::Ok();
}

Result<TrajectoryCheck> CheckTrajectory(const StructureDistance& field, const Envelope& envelope,
                                        std::span<const PoseSample> trajectory,
                                        const CollisionOptions& o) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  if (trajectory.empty()) return InvalidArgument("check trajectory: no samples");
  for (size_t i = 1; i < trajectory.size(); ++i)
    if (!(trajectory[i].t_s > trajectory[i - 1].t_s))
      return InvalidArgument("check trajectory: sample " + std::to_string(i) +
                             " is not later than the one before");
  HAZMAP_ASSIGN_OR_RETURN(auto spheres, EnvelopeSpheres(envelope));
  TrajectoryCheck out;
  out.samples.resize(trajectory.size());
  for (size_t i = 0; i < trajectory.size(); ++i) {
    SampleClearance& s = out.samples[i];
    s.t_s = trajectory[i].t_s;
    s.clearance_m = INFINITY;
    for (const auto& [centre, radius] : spheres) {
      Eigen::Vector3d at;
      const Eigen::Vector3d c = trajectory[i].T_world_machine * centre;
      const double d = field.Distance(c, &at) - radius;
      if (d < s.clearance_m) {
        s.clearance_m = d;
        s.nearest_m = at;
      }
    }
    if (s.clearance_m < out.min_clearance_m) {
      out.min_clearance_m = s.clearance_m;
      out.min_sample = i;
    }
  }
  // Breaches: runs of samples below the safe distance; each is warned at the
  // first sample within the horizon before it.
  size_t warn_from = 0;
  for (size_t i = 0; i < out.samples.size();) {
    if (out.samples[i].clearance_m >= o.safe_distance_m) {
      ++i;
      continue;
    }
    CollisionWarning w;
    w.first_sample = i;
    w.breach_s = out.samples[i].t_s;
    w.min_clearance_m = INFINITY;
    size_t j = i;
    for (; j < out.samples.size() && out.samples[j].clearance_m < o.safe_distance_m; ++j) {
      w.min_clearance_m = std::min(w.min_clearance_m, out.samples[j].clearance_m);
      if (std::isnan(w.contact_s) && out.samples[j].clearance_m <= 0)
        w.contact_s = out.samples[j].t_s;
    }
    w.last_sample = j - 1;
    size_t k = i;
    while (k > warn_from && out.samples[k - 1].t_s >= w.breach_s - o.horizon_s) --k;
    w.warn_s = out.samples[k].t_s;
    w.lead_s = w.breach_s - w.warn_s;
    out.warnings.push_back(w);
    out.clear = false;
    warn_from = j;
    i = j;
  }
  return out;
}

}  // namespace hazmap::planning
