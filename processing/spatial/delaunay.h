// Delaunay triangulation of points in the plane by Bowyer–Watson insertion
// (the unloader paper's method): points are snapped to an integer grid so the
// orientation and in-circle predicates are exact (int64 and a double filter
// over __int128), inserted in Hilbert-curve order, located by walking from the
// last insertion, and the hull is closed by ghost triangles through a vertex
// at infinity, so the result is the exact triangulation of the convex hull.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"

namespace hazmap::spatial {

struct DelaunayOptions {
  // Grid the input is snapped to, in the input's units. The snapped points
  // must span fewer than 2^26 cells per axis (6.7 km at the default 0.1 mm).
  double resolution = 1e-4;

  Status Validate() const;  // INVALID_ARGUMENT naming the bad value
};

struct Triangulation {
  inline static constexpr int32_t kHull = -1;
  std::vector<Eigen::Vector2d> points;  // the snapped input, in input order
  std::vector<std::array<int32_t, 2>>
      cells;  // the same in grid cells: points = origin + cells * resolution
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();
  double resolution = 0;
  std::vector<uint32_t> vertex_of;                 // input index -> first point at its place
  std::vector<std::array<uint32_t, 3>> triangles;  // counter-clockwise
  // neighbours[t][i]: the triangle across the edge opposite triangles[t][i], or kHull.
  std::vector<std::array<int32_t, 3>> neighbours;
  uint64_t duplicates = 0;      // input points at the place of an earlier one
  uint64_t exact_incircle = 0;  // in-circle tests the double filter could not decide
};

// INVALID_ARGUMENT for non-finite points, a span too wide for the grid, or
// fewer than three distinct non-collinear points. CANCELLED on request.
Result<Triangulation> Delaunay(std::span<const Eigen::Vector2d> points,
                               const DelaunayOptions& options, const Interrupter& interrupter);

// Exact predicates on the triangulation's snapped points (indices into
// `points`): > 0 counter-clockwise / inside the circumcircle of a, b, c.
int Orientation(const Triangulation& t, uint32_t a, uint32_t b, uint32_t c);
int InCircle(const Triangulation& t, uint32_t a, uint32_t b, uint32_t c, uint32_t d);

// The interior edges whose opposite vertex lies strictly inside the
// neighbouring triangle's circumcircle (0 for a Delaunay triangulation),
// triangles that are not counter-clockwise or whose adjacency is not mutual,
// and distinct points left out.
struct DelaunayCheck {
  uint64_t empty_circle_violations = 0;
  uint64_t bad_triangles = 0;
  uint64_t missing_points = 0;  // distinct points in no triangle
};
DelaunayCheck CheckDelaunay(const Triangulation& t);

}  // namespace hazmap::spatial
