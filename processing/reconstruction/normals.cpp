#include "processing/reconstruction/normals.h"

#include <tbb/enumerable_thread_specific.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <limits>
#include <optional>
#include <string>
#include <unordered_set>

#include "processing/core/voxel_key.h"
#include "processing/spatial/k_nearest.h"

namespace hazmap::reconstruction {
namespace {

using Eigen::Vector3d;
using Eigen::Vector3f;

// Nearest sensor position to a point: the 27 cells around it first, else an
// even subsample of all positions (points far from every pose are rare).
class Viewpoints {
 public:
  Viewpoints(const std::vector<Vector3d>& positions, double cell_m) {
    // One position per 0.5 m cell: a walk lingers, and the search cost grows
    // with the positions in reach, not with the resolution needed.
    std::unordered_set<uint64_t> seen;
    for (const Vector3d& p : positions)
      if (seen.insert(VoxelKeyOf(p, 0.5)).second) cloud_.xyz_m.push_back(p.cast<float>());
    buckets_.emplace(cloud_, cell_m);
    const size_t step = std::max<size_t>(1, cloud_.size() / 256);
    for (size_t i = 0; i < cloud_.size(); i += step) sample_.push_back(cloud_.xyz_m[i]);
  }

  // The positions in the 27 cells around one: consecutive points mostly
  // share theirs, so each thread keeps the last cell's.
  struct Near {
    uint64_t key = ~uint64_t{0};
    std::vector<Vector3f> positions;
  };

  Vector3f Nearest(const Vector3f& p, Near& near) const {
    if (const uint64_t key = buckets_->Key(p); key != near.key) {
      int64_t cx, cy, cz;
      UnpackVoxelKey(key, &cx, &cy, &cz);
      near.key = key;
      near.positions.clear();
      for (int64_t dz = -1; dz <= 1; ++dz)
        for (int64_t dy = -1; dy <= 1; ++dy)
          for (int64_t dx = -1; dx <= 1; ++dx)
            if (const auto* idx = buckets_->Find(cx + dx, cy + dy, cz + dz))
              for (uint32_t i : *idx) near.positions.push_back(cloud_.xyz_m[i]);
    }
    const std::vector<Vector3f>& candidates = near.positions.empty() ? sample_ : near.positions;
    float best = std::numeric_limits<float>::max();
    Vector3f out = candidates.front();
    for (const Vector3f& v : candidates)
      if (const float d = (v - p).squaredNorm(); d < best) best = d, out = v;
    return out;
  }

 private:
  PointCloud cloud_;
  std::optional<spatial::PointBuckets> buckets_;
  std::vector<Vector3f> sample_;
};

}  // namespace

Status NormalOptions::Validate() const {
  if (k < 1 || k > 256 || !(search_radius_m > 0))
    return InvalidArgument("normals: k in [1, 256] and search_radius_m > 0");
  if (!(viewpoint_cell_m > 0)) return InvalidArgument("normals: viewpoint_cell_m must be > 0");
  return Status::Ok();
}

Result<NormalStats> EstimateNormals(PointCloud& cloud, const std::vector<Vector3d>& viewpoints,
                                    const NormalOptions& o, const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  if (viewpoints.empty()) return InvalidArgument("normals: need at least one sensor position");
  PointCloud positions;
  for (const Vector3d& v : viewpoints) positions.xyz_m.push_back(v.cast<float>());
  HAZMAP_RETURN_IF_ERROR(spatial::CheckVoxelKeyRange(positions, o.viewpoint_cell_m, "normals"));
  const Viewpoints sensors(viewpoints, o.viewpoint_cell_m);
  NormalStats stats;
  stats.points = cloud.size();
  cloud.normal.assign(cloud.size(), Vector3f::Zero());
  std::vector<uint8_t> fitted(cloud.size(), 0), flipped(cloud.size(), 0);
  tbb::enumerable_thread_specific<Viewpoints::Near> nears;
  HAZMAP_RETURN_IF_ERROR(spatial::VisitKNearest(
      cloud, {o.k, o.search_radius_m}, interrupter,
      [&](uint32_t i, const Vector3f& p, std::span<const spatial::Neighbour> nearest) {
        const Vector3f to_sensor = sensors.Nearest(p, nears.local()) - p;
        Vector3f n = to_sensor.normalized();
        if (nearest.size() >= 3) {
          // Covariance about the neighbourhood's mean, in double for thin patches.
          Vector3d mean = p.cast<double>();
          for (const spatial::Neighbour& q : nearest) mean += q.xyz_m.cast<double>();
          mean /= double(nearest.size() + 1);
          // The six sums by hand: Eigen's 3x3 outer products went through
          // the stack and stalled on store forwarding (a quarter of the time).
          double xx = 0, xy = 0, xz = 0, yy = 0, yz = 0, zz = 0;
          auto add = [&](const Vector3f& q) {
            const double dx = q.x() - mean.x(), dy = q.y() - mean.y(), dz = q.z() - mean.z();
            xx += dx * dx, xy += dx * dy, xz += dx * dz, yy += dy * dy, yz += dy * dz,
                zz += dz * dz;
          };
          add(p);
          for (const spatial::Neighbour& q : nearest) add(q.xyz_m);
          Eigen::Matrix3d cov;
          cov << xx, xy, xz, xy, yy, yz, xz, yz, zz;
          Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
          eig.computeDirect(
              cov);  // closed form for 3x3: several times the iterative solver's speed
          n = eig.eigenvectors().col(0).cast<float>().normalized();
          fitted[i] = 1;
          if (n.dot(to_sensor) < 0) n = -n, flipped[i] = 1;
        }
        if (!n.allFinite() || n.squaredNorm() == 0) n = Vector3f::UnitZ();  // sensor at the point
        cloud.normal[i] = n;
      }));
  for (size_t i = 0; i < cloud.size(); ++i) stats.fitted += fitted[i], stats.flipped += flipped[i];
  interrupter.progress(1.0, std::to_string(stats.fitted) + " normals fitted");
  return stats;
}

}  // namespace hazmap::reconstruction
