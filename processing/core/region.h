// Query regions in the world frame: axis-aligned and oriented boxes.
#pragma once

#include <Eigen/Geometry>
#include <variant>

#include "processing/core/status.h"

namespace hazmap {

struct AxisAlignedBox {
  Eigen::Vector3d min_m;
  Eigen::Vector3d max_m;
};

// Points p with |R^T (p - center)| <= half_extents per axis, R = world <- box.
struct OrientedBox {
  Eigen::Vector3d center_m;
  Eigen::Vector3d half_extents_m;
  Eigen::Quaterniond rotation;
};

class Region {
 public:
  // Validates the box: finite values, min <= max, non-negative extents, a
  // quaternion of non-zero norm (it is normalised).
  static Result<Region> FromAxisAligned(const AxisAlignedBox& box);
  static Result<Region> FromOriented(const OrientedBox& box);

  bool Contains(const Eigen::Vector3d& p_world) const;
  // The tightest axis-aligned box around the region.
  AxisAlignedBox Bounds() const;
  // The box itself when the region is axis-aligned, else nullptr.
  const AxisAlignedBox* axis_aligned() const { return std::get_if<AxisAlignedBox>(&shape_); }

 private:
  explicit Region(std::variant<AxisAlignedBox, OrientedBox> shape) : shape_(std::move(shape)) {}
  std::variant<AxisAlignedBox, OrientedBox> shape_;
};

}  // namespace hazmap
