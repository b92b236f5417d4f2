#include "processing/core/camera.h"

namespace hazmap {

std::optional<Eigen::Vector2d> CameraModel::Project(const Eigen::Vector3d& p) const {
  if (!(p.z() > 1e-6)) return std::nullopt;
  const double x = p.x() / p.z(), y = p.y() / p.z();
  const double r2 = x * x + y * y;
  // Radtan is only monotonic near the centre: far outside the image it folds back.
  if (r2 > 4.0) return std::nullopt;
  const double radial = 1 + k1 * r2 + k2 * r2 * r2;
  const double xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
  const double yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  const Eigen::Vector2d uv(fx * xd + cx, fy * yd + cy);
  if (uv.x() < -0.5 || uv.y() < -0.5 || uv.x() > width - 0.5 || uv.y() > height - 0.5)
    return std::nullopt;
  return uv;
}

}  // namespace hazmap
