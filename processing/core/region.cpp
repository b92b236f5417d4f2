#include "processing/core/region.h"

#include <cmath>
#include <string>

namespace hazmap {
namespace {

bool Finite(const Eigen::Vector3d& v) { return v.allFinite(); }

std::string Str(const Eigen::Vector3d& v) {
  return "(" + std::to_string(v.x()) + ", " + std::to_string(v.y()) + ", " + std::to_string(v.z()) +
         ")";
}

}  // namespace

Result<Region> Region::FromAxisAligned(const AxisAlignedBox& box) {
  if (!Finite(box.min_m) || !Finite(box.max_m)) {
    return InvalidArgument("box has a NaN or infinite coordinate: min " + Str(box.min_m) +
                           ", max " + Str(box.max_m));
  }
  for (int i = 0; i < 3; ++i) {
    if (box.min_m[i] > box.max_m[i]) {
      return InvalidArgument("box min > max on axis " + std::string(1, "xyz"[i]) + ": min " +
                             Str(box.min_m) + ", max " + Str(box.max_m));
    }
  }
  return Region(box);
}

Result<Region> Region::FromOriented(const OrientedBox& box) {
  if (!Finite(box.center_m) || !Finite(box.half_extents_m) || !box.rotation.coeffs().allFinite()) {
    return InvalidArgument("oriented box has a NaN or infinite value");
  }
  if ((box.half_extents_m.array() < 0).any()) {
    return InvalidArgument("oriented box has a negative half extent " + Str(box.half_extents_m));
  }
  const double norm = box.rotation.norm();
  if (norm < 1e-9) return InvalidArgument("oriented box rotation quaternion has zero norm");
  OrientedBox normalised = box;
  normalised.rotation.normalize();
  return Region(normalised);
}

bool Region::Contains(const Eigen::Vector3d& p) const {
  if (const auto* a = std::get_if<AxisAlignedBox>(&shape_)) {
    return (p.array() >= a->min_m.array()).all() && (p.array() <= a->max_m.array()).all();
  }
  const auto& o = std::get<OrientedBox>(shape_);
  const Eigen::Vector3d local = o.rotation.conjugate() * (p - o.center_m);
  return (local.array().abs() <= o.half_extents_m.array()).all();
}

AxisAlignedBox Region::Bounds() const {
  if (const auto* a = std::get_if<AxisAlignedBox>(&shape_)) return *a;
  const auto& o = std::get<OrientedBox>(shape_);
  // Extent of a rotated box along each world axis: |R| * half_extents.
  const Eigen::Vector3d extent = o.rotation.toRotationMatrix().cwiseAbs() * o.half_extents_m;
  return {o.center_m - extent, o.center_m + extent};
}

}  // namespace hazmap
