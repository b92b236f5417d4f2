#include "processing/accumulate.h"

#include "processing/voxel_key.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <unordered_map>

namespace hazmap {
namespace {

struct VoxelSum {
  double x = 0, y = 0, z = 0;
  double intensity = 0;
  uint32_t count = 0;
};

}  // namespace

struct VoxelAccumulator::Impl {
  AccumulateOptions options;
  std::unordered_map<uint64_t, VoxelSum> voxels;
  uint64_t points_added = 0;
  bool all_have_intensity = true;
  bool any_frame = false;
};

VoxelAccumulator::VoxelAccumulator(const AccumulateOptions& options)
    : impl_(std::make_unique<Impl>()) {
  impl_->options = options;
}
VoxelAccumulator::~VoxelAccumulator() = default;
VoxelAccumulator::VoxelAccumulator(VoxelAccumulator&&) noexcept = default;
VoxelAccumulator& VoxelAccumulator::operator=(VoxelAccumulator&&) noexcept = default;

Status VoxelAccumulator::Validate(const AccumulateOptions& o) {
  if (!(o.voxel_size_m > 0) || !std::isfinite(o.voxel_size_m)) {
    return InvalidArgument("voxel_size_m must be a positive number, got " +
                           std::to_string(o.voxel_size_m));
  }
  if (!(o.min_range_m >= 0) || !(o.max_range_m > o.min_range_m)) {
    return InvalidArgument("need 0 <= min_range_m < max_range_m, got " +
                           std::to_string(o.min_range_m) + " and " + std::to_string(o.max_range_m));
  }
  return Status::Ok();
}

Status VoxelAccumulator::Add(const PointCloud& frame, const Eigen::Isometry3d& T_world_lidar) {
  Impl& s = *impl_;
  const double inv = 1.0 / s.options.voxel_size_m;
  const double min_r2 = s.options.min_range_m * s.options.min_range_m;
  const double max_r2 = s.options.max_range_m * s.options.max_range_m;
  const bool has_i = frame.has_intensity();
  s.all_have_intensity = s.all_have_intensity && has_i;
  s.any_frame = true;
  for (size_t i = 0; i < frame.size(); ++i) {
    const Eigen::Vector3d p_lidar = frame.xyz_m[i].cast<double>();
    if (!p_lidar.allFinite()) continue;
    const double r2 = p_lidar.squaredNorm();
    if (r2 < min_r2 || r2 > max_r2) continue;
    const Eigen::Vector3d p = T_world_lidar * p_lidar;
    int64_t k[3];
    for (int a = 0; a < 3; ++a) {
      k[a] = static_cast<int64_t>(std::floor(p[a] * inv));
      if (!InVoxelKeyRange(k[a])) {
        return OutOfRange("point (" + std::to_string(p.x()) + ", " + std::to_string(p.y()) + ", " +
                          std::to_string(p.z()) + ") is outside the accumulator's key range");
      }
    }
    VoxelSum& v = s.voxels[PackVoxelKey(k[0], k[1], k[2])];
    v.x += p.x();
    v.y += p.y();
    v.z += p.z();
    if (has_i) v.intensity += frame.intensity[i];
    ++v.count;
    ++s.points_added;
  }
  return Status::Ok();
}

size_t VoxelAccumulator::voxel_count() const { return impl_->voxels.size(); }
uint64_t VoxelAccumulator::points_added() const { return impl_->points_added; }

PointCloud VoxelAccumulator::Extract() const {
  const Impl& s = *impl_;
  std::vector<std::pair<uint64_t, const VoxelSum*>> ordered;
  ordered.reserve(s.voxels.size());
  for (const auto& [key, sum] : s.voxels) ordered.emplace_back(key, &sum);
  std::sort(ordered.begin(), ordered.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  const bool intensity = s.any_frame && s.all_have_intensity;
  PointCloud out;
  out.xyz_m.reserve(ordered.size());
  if (intensity) out.intensity.reserve(ordered.size());
  out.count.reserve(ordered.size());
  for (const auto& [key, v] : ordered) {
    out.count.push_back(static_cast<uint32_t>(v->count));
    const double n = v->count;
    out.xyz_m.emplace_back(static_cast<float>(v->x / n), static_cast<float>(v->y / n),
                           static_cast<float>(v->z / n));
    if (intensity) out.intensity.push_back(static_cast<float>(v->intensity / n));
  }
  return out;
}

}  // namespace hazmap
