#include "processing/visibility/visibility.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>

#include "processing/spatial/delaunay.h"

namespace hazmap::visibility {
namespace {

constexpr uint32_t kNoTriangle = std::numeric_limits<uint32_t>::max();
constexpr double kPi = 3.14159265358979323846;

// Cube-map faces: +x, -x, +y, -y, +z, -z. A direction on face f projects
// gnomonically to (u, v) = (d[j], d[k]) / |d[axis]|, which maps great circles
// (the hull's edges) to straight lines, so hull triangles rasterise exactly.
struct Face {
  int axis, j, k;
  float sign;
};
constexpr Face kFaces[6] = {{0, 1, 2, 1.f},  {0, 1, 2, -1.f}, {1, 0, 2, 1.f},
                            {1, 0, 2, -1.f}, {2, 0, 1, 1.f},  {2, 0, 1, -1.f}};

// The spherical Delaunay triangulation of `dirs` (unit vectors), which is
// their convex hull: the planar Delaunay triangulation of their stereographic
// projection from a pole in a gap between them, since the projection maps
// circles on the sphere to circles in the plane. It lacks the triangles whose
// circumcircle holds the pole, which span the field of view's gap around it.
// Of the rest, those whose plane leaves the origin on the far side from the
// pole (the flat back of a hull over a narrow field of view) are dropped.
Result<std::vector<std::array<int, 3>>> SphericalDelaunay(const std::vector<double>& dirs) {
  const size_t n = dirs.size() / 3;
  auto dir = [&](size_t i) {
    return Eigen::Vector3d(dirs[3 * i], dirs[3 * i + 1], dirs[3 * i + 2]);
  };
  // The pole: of the axes and the direction opposite the mean, the one
  // farthest from every direction (a gap of the field of view).
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < n; ++i) mean += dir(i);
  std::vector<Eigen::Vector3d> candidates = {Eigen::Vector3d::UnitZ(), -Eigen::Vector3d::UnitZ(),
                                             Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitX(),
                                             Eigen::Vector3d::UnitY(), -Eigen::Vector3d::UnitY()};
  if (mean.norm() > 1e-6 * double(n)) candidates.insert(candidates.begin(), -mean.normalized());
  Eigen::Vector3d pole;
  double gap = -1;  // 1 - cos of the angle from the pole to the nearest direction
  for (const Eigen::Vector3d& c : candidates) {
    double nearest = 2;
    for (size_t i = 0; i < n && nearest > gap; ++i)
      nearest = std::min(nearest, 1.0 - dir(i).dot(c));
    if (nearest > gap) gap = nearest, pole = c;
  }
  if (gap < 1e-3)
    return InvalidArgument(
        "visible volume: the frame's directions surround the sensor, leaving no gap of 2.6 degrees "
        "to project them from");
  const Eigen::Vector3d u = pole.unitOrthogonal(), v = pole.cross(u);
  std::vector<Eigen::Vector2d> plane(n);
  double reach = 0;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d d = dir(i);
    plane[i] = Eigen::Vector2d(d.dot(u), d.dot(v)) / (1.0 - d.dot(pole));
    reach = std::max(reach, plane[i].cwiseAbs().maxCoeff());
  }
  spatial::DelaunayOptions options;
  options.resolution = std::max(1e-12, 2 * reach / double(1 << 25));  // within the grid's span
  Result<spatial::Triangulation> t = spatial::Delaunay(plane, options, {});
  if (!t.ok())
    return InvalidArgument("visible volume: the frame's directions span no volume (" +
                           t.status().message() + ")");
  std::vector<std::array<int, 3>> triangles;
  triangles.reserve(t->triangles.size());
  for (const auto& tri : t->triangles) {
    const Eigen::Vector3d a = dir(tri[0]), b = dir(tri[1]), c = dir(tri[2]);
    const Eigen::Vector3d normal = (b - a).cross(c - a);
    const double norm = normal.norm();
    if (!(norm > 0)) continue;
    const double origin_side = -normal.dot(a) / norm, pole_side = normal.dot(pole - a) / norm;
    if (origin_side * pole_side > 0 && std::abs(origin_side) >= 1e-6)
      triangles.push_back({int(tri[0]), int(tri[1]), int(tri[2])});
  }
  return triangles;
}

// Each vertex's range averaged with its hull neighbours' on the same surface
// (within `smoothing_step_m`): the frame's range noise shrinks by about the
// square root of the neighbour count, so a small margin suffices and the
// backs of thin plates stay outside. Neighbours across a depth edge are not
// averaged, so edges stay sharp.
std::vector<float> SmoothRanges(const std::vector<std::array<int, 3>>& triangles,
                                const std::vector<float>& ranges,
                                const VisibleVolumeOptions& options) {
  if (options.smoothing_step_m <= 0) return ranges;
  // An edge lies in two triangles (one along the gap the triangulation was
  // projected from), so a neighbour is seen twice: the vertex itself counts
  // twice too.
  std::vector<double> sum(ranges.size());
  std::vector<int> count(ranges.size(), 2);
  for (size_t i = 0; i < ranges.size(); ++i) sum[i] = 2.0 * ranges[i];
  for (const auto& t : triangles)
    for (int e = 0; e < 3; ++e) {
      const int a = t[e], b = t[(e + 1) % 3];
      if (std::abs(ranges[a] - ranges[b]) > options.smoothing_step_m) continue;
      sum[a] += ranges[b], ++count[a];
      sum[b] += ranges[a], ++count[b];
    }
  std::vector<float> out(ranges.size());
  for (size_t i = 0; i < ranges.size(); ++i) out[i] = static_cast<float>(sum[i] / count[i]);
  return out;
}

float BinCentre(int i, int bins) { return -1.f + (2.f * static_cast<float>(i) + 1.f) / bins; }

}  // namespace

bool LidarFov::Contains(const Eigen::Vector3d& d) const {
  const double elevation_deg = std::atan2(d.z(), std::hypot(d.x(), d.y())) * 180.0 / kPi;
  if (elevation_deg < elevation_min_deg || elevation_deg > elevation_max_deg) return false;
  if (horizontal_deg >= 360.0) return true;
  return std::abs(std::atan2(d.y(), d.x())) * 180.0 / kPi <= 0.5 * horizontal_deg;
}

Status VisibleVolumeOptions::Validate() const {
  if (!(fov.elevation_min_deg < fov.elevation_max_deg) || !(fov.horizontal_deg > 0) ||
      !(fov.min_range_m >= 0) || !(fov.max_range_m > fov.min_range_m))
    return InvalidArgument("visible volume: field of view is empty or malformed");
  if (face_bins < 8 || face_bins > 4096)
    return InvalidArgument("visible volume: face_bins must be in [8, 4096]");
  if (!(expansion_m >= 0)) return InvalidArgument("visible volume: expansion_m must be >= 0");
  return Status::Ok();
}

Result<VisibleVolume> VisibleVolume::Build(const std::vector<Eigen::Vector3f>& frame_sensor,
                                           const VisibleVolumeOptions& options) {
  HAZMAP_RETURN_IF_ERROR(options.Validate());
  const LidarFov& fov = options.fov;

  std::vector<double> dirs;
  std::vector<float> ranges;
  dirs.reserve(3 * frame_sensor.size());
  ranges.reserve(frame_sensor.size());
  for (const Eigen::Vector3f& p : frame_sensor) {
    const float r = p.norm();
    if (!std::isfinite(r) || r < options.min_point_range_m || r > fov.max_range_m) continue;
    const Eigen::Vector3d d = p.cast<double>() / r;
    if (!fov.Contains(d)) continue;
    dirs.insert(dirs.end(), {d.x(), d.y(), d.z()});
    ranges.push_back(r);
  }
  if (ranges.size() < 4)
    return InvalidArgument("visible volume: the frame has " + std::to_string(ranges.size()) +
                           " points in the field of view; need at least 4");
  HAZMAP_ASSIGN_OR_RETURN(auto hull, SphericalDelaunay(dirs));
  const std::vector<std::array<int, 3>>& triangles = hull;
  const std::vector<double>& unit = dirs;
  if (triangles.empty())
    return InvalidArgument("visible volume: the frame's directions span no volume");

  VisibleVolume v;
  v.face_bins_ = options.face_bins;
  v.min_range2_ = static_cast<float>(fov.min_range_m * fov.min_range_m);
  v.max_range2_ = static_cast<float>(fov.max_range_m * fov.max_range_m);
  v.bounds_sensor_.extend(Eigen::Vector3f::Zero());
  const std::vector<float> surface = SmoothRanges(triangles, ranges, options);
  auto lifted = [&](int i) {
    const Eigen::Vector3d d(unit[3 * i], unit[3 * i + 1], unit[3 * i + 2]);
    return Eigen::Vector3d(d * (surface[i] + options.expansion_m));
  };
  v.planes_.reserve(triangles.size());
  for (const auto& t : triangles) {
    const Eigen::Vector3d a = lifted(t[0]), b = lifted(t[1]), c = lifted(t[2]);
    Eigen::Vector3d n = (b - a).cross(c - a);
    const double norm = n.norm();
    Eigen::Vector4f plane(0.f, 0.f, 0.f, -1.f);  // degenerate: nothing inside
    if (norm > 1e-12) {
      n /= norm;
      double offset = n.dot(a);
      if (offset < 0) n = -n, offset = -offset;
      if (offset > 1e-4) plane << n.cast<float>(), static_cast<float>(offset);
    }
    v.planes_.push_back(plane);
    for (const auto* p : {&a, &b, &c}) v.bounds_sensor_.extend(p->cast<float>());
  }

  // Rasterise every triangle onto the faces that hold all three of its
  // vertices in front: each bin centre takes the triangle that contains it.
  const int bins = options.face_bins;
  v.bin_triangle_.assign(static_cast<size_t>(6) * bins * bins, kNoTriangle);
  const float half = 0.5f * bins;
  for (size_t ti = 0; ti < triangles.size(); ++ti) {
    if (v.planes_[ti].w() < 0) continue;
    for (int f = 0; f < 6; ++f) {
      const Face& face = kFaces[f];
      Eigen::Vector2f uv[3];
      bool in_front = true;
      for (int k = 0; k < 3 && in_front; ++k) {
        const double* d = &unit[3 * triangles[ti][k]];
        const double along = face.sign * d[face.axis];
        if (along < 1e-3) {
          in_front = false;
          break;
        }
        uv[k] = Eigen::Vector2f(static_cast<float>(d[face.j] / along),
                                static_cast<float>(d[face.k] / along));
      }
      if (!in_front) continue;
      const Eigen::Vector2f lo = uv[0].cwiseMin(uv[1]).cwiseMin(uv[2]);
      const Eigen::Vector2f hi = uv[0].cwiseMax(uv[1]).cwiseMax(uv[2]);
      if (lo.x() > 1.f || lo.y() > 1.f || hi.x() < -1.f || hi.y() < -1.f) continue;
      const int i0 = std::max(0, static_cast<int>(std::ceil((lo.x() + 1.f) * half - 0.5f)));
      const int i1 = std::min(bins - 1, static_cast<int>(std::floor((hi.x() + 1.f) * half - 0.5f)));
      const int j0 = std::max(0, static_cast<int>(std::ceil((lo.y() + 1.f) * half - 0.5f)));
      const int j1 = std::min(bins - 1, static_cast<int>(std::floor((hi.y() + 1.f) * half - 0.5f)));
      if (i0 > i1 || j0 > j1) continue;
      const float area =
          (uv[1] - uv[0]).x() * (uv[2] - uv[0]).y() - (uv[1] - uv[0]).y() * (uv[2] - uv[0]).x();
      if (area == 0.f) continue;
      const float s = area > 0 ? 1.f : -1.f;
      auto edge = [&](int e, float x, float y) {
        const Eigen::Vector2f& p0 = uv[e];
        const Eigen::Vector2f& p1 = uv[(e + 1) % 3];
        return s * ((p1.x() - p0.x()) * (y - p0.y()) - (p1.y() - p0.y()) * (x - p0.x()));
      };
      uint32_t* face_bins = &v.bin_triangle_[static_cast<size_t>(f) * bins * bins];
      for (int j = j0; j <= j1; ++j) {
        const float y = BinCentre(j, bins);
        for (int i = i0; i <= i1; ++i) {
          const float x = BinCentre(i, bins);
          if (edge(0, x, y) >= 0 && edge(1, x, y) >= 0 && edge(2, x, y) >= 0)
            face_bins[static_cast<size_t>(j) * bins + i] = static_cast<uint32_t>(ti);
        }
      }
    }
  }
  // Directions outside the field of view are never visible. Elevation bounds
  // as bounds on z / |d|, so the 1.5 M bin centres need no trigonometry.
  const double sin_lo = std::sin(fov.elevation_min_deg * kPi / 180.0);
  const double sin_hi = std::sin(fov.elevation_max_deg * kPi / 180.0);
  const bool full_circle = fov.horizontal_deg >= 360.0;
  for (int f = 0; f < 6; ++f) {
    const Face& face = kFaces[f];
    for (int j = 0; j < bins; ++j) {
      uint32_t* row = &v.bin_triangle_[(static_cast<size_t>(f) * bins + j) * bins];
      if (full_circle) {
        // Along a row, z / |d| = Z / sqrt(1 + u^2 + w^2), with Z (z on the
        // row: w or the face's sign) and w fixed and u^2 in [0, 1]. A row
        // surely inside or outside the elevation band, by far more than
        // rounding, needs no test of its own bins.
        const double w = BinCentre(j, bins);
        const double z = face.axis == 2 ? face.sign : w;
        const double a = z / std::sqrt(1 + w * w), b = z / std::sqrt(2 + w * w);
        const double s_min = std::min(a, b), s_max = std::max(a, b), margin = 1e-9;
        if (s_min > sin_lo + margin && s_max < sin_hi - margin) continue;
        if (s_max < sin_lo - margin || s_min > sin_hi + margin) {
          std::fill(row, row + bins, kNoTriangle);
          continue;
        }
      }
      for (int i = 0; i < bins; ++i) {
        uint32_t& bin = row[i];
        if (bin == kNoTriangle) continue;
        Eigen::Vector3d d;
        d[face.axis] = face.sign;
        d[face.j] = BinCentre(i, bins);
        d[face.k] = BinCentre(j, bins);
        const double s = d.z() / d.norm();
        if (s < sin_lo || s > sin_hi || (!full_circle && !fov.Contains(d))) bin = kNoTriangle;
      }
    }
  }
  return v;
}

inline int VisibleVolume::BinOf(const Eigen::Vector3f& p) const {
  const float ax = std::abs(p.x()), ay = std::abs(p.y()), az = std::abs(p.z());
  int face;
  float a, u, w;
  if (ax >= ay && ax >= az) {
    face = p.x() >= 0 ? 0 : 1, a = ax, u = p.y(), w = p.z();
  } else if (ay >= az) {
    face = p.y() >= 0 ? 2 : 3, a = ay, u = p.x(), w = p.z();
  } else {
    face = p.z() >= 0 ? 4 : 5, a = az, u = p.x(), w = p.y();
  }
  const float scale = 0.5f * face_bins_ / a;
  const int i = std::min(face_bins_ - 1, std::max(0, static_cast<int>((u + a) * scale)));
  const int j = std::min(face_bins_ - 1, std::max(0, static_cast<int>((w + a) * scale)));
  return (face * face_bins_ + j) * face_bins_ + i;
}

bool VisibleVolume::Contains(const Eigen::Vector3f& p) const {
  const float r2 = p.squaredNorm();
  if (!(r2 >= min_range2_ && r2 <= max_range2_) || r2 == 0.f || planes_.empty()) return false;
  const uint32_t tri = bin_triangle_[BinOf(p)];
  if (tri == kNoTriangle) return false;
  const Eigen::Vector4f& plane = planes_[tri];
  return plane.head<3>().dot(p) <= plane.w();
}

size_t VisibleVolume::Classify(const Eigen::Vector3f* points_world, size_t count,
                               const Eigen::Isometry3d& T_world_sensor, uint8_t* visible) const {
  const Eigen::Isometry3f T_sensor_world = T_world_sensor.inverse().cast<float>();
  const Eigen::Matrix3f R = T_sensor_world.linear();
  const Eigen::Vector3f t = T_sensor_world.translation();
  size_t kept = 0;
  for (size_t i = 0; i < count; ++i) {
    const bool in = Contains(R * points_world[i] + t);
    visible[i] = in;
    kept += in;
  }
  return kept;
}

}  // namespace hazmap::visibility
