// Bowyer–Watson against brute force (every point against every circumcircle)
// and against CGAL's Delaunay_triangulation_2 on the same snapped points.
#include <CGAL/Delaunay_triangulation_2.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>

#include "processing/spatial/delaunay.h"

namespace hazmap {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Cgal = CGAL::Delaunay_triangulation_2<Kernel>;

// Every point against every triangle's circumcircle, exactly.
uint64_t BruteForceViolations(const spatial::Triangulation& t) {
  uint64_t bad = 0;
  for (const auto& tri : t.triangles)
    for (uint32_t p = 0; p < t.points.size(); ++p)
      if (t.vertex_of[p] == p && spatial::InCircle(t, tri[0], tri[1], tri[2], p) > 0) ++bad;
  return bad;
}

// Triangles as sorted vertex triples in grid cells: CGAL triangulates the
// snapped points in cell units (integers, exact in double), the very points
// our predicates see.
using Key = std::array<std::pair<double, double>, 3>;
Key TriangleKey(std::array<std::pair<double, double>, 3> k) {
  std::sort(k.begin(), k.end());
  return k;
}

std::pair<double, double> Cell(const spatial::Triangulation& t, uint32_t i) {
  return {double(t.cells[i][0]), double(t.cells[i][1])};
}

std::set<Key> CgalTriangles(const spatial::Triangulation& t) {
  std::vector<Kernel::Point_2> pts;
  for (uint32_t i = 0; i < t.cells.size(); ++i)
    pts.emplace_back(Cell(t, i).first, Cell(t, i).second);
  Cgal dt(pts.begin(), pts.end());
  std::set<Key> out;
  for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) {
    Key k;
    for (int i = 0; i < 3; ++i) k[i] = {f->vertex(i)->point().x(), f->vertex(i)->point().y()};
    out.insert(TriangleKey(k));
  }
  return out;
}

std::set<Key> OurTriangles(const spatial::Triangulation& t) {
  std::set<Key> out;
  for (const auto& tri : t.triangles)
    out.insert(TriangleKey({Cell(t, tri[0]), Cell(t, tri[1]), Cell(t, tri[2])}));
  return out;
}

TEST(Delaunay, RandomPointsHaveEmptyCircumcirclesAndMatchCgal) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-50, 50);
  std::vector<Eigen::Vector2d> pts(600);
  for (auto& p : pts) p = {u(rng), u(rng)};
  Result<spatial::Triangulation> t = spatial::Delaunay(pts, {}, {});
  ASSERT_TRUE(t.ok()) << t.status().message();
  EXPECT_EQ(BruteForceViolations(*t), 0u);
  const spatial::DelaunayCheck check = spatial::CheckDelaunay(*t);
  EXPECT_EQ(check.bad_triangles, 0u);
  EXPECT_EQ(check.empty_circle_violations, 0u);
  EXPECT_EQ(check.missing_points, 0u);
  // General position: the triangulation is unique, so it is CGAL's exactly.
  EXPECT_EQ(OurTriangles(*t), CgalTriangles(*t));
}

TEST(Delaunay, GridsWithCocircularPointsDuplicatesAndCollinearHullsStayValid) {
  // A lattice: every unit square's four corners are cocircular, the hull has
  // collinear points, and some points are repeated.
  std::vector<Eigen::Vector2d> pts;
  for (int y = 0; y < 25; ++y)
    for (int x = 0; x < 30; ++x) pts.emplace_back(0.05 * x, 0.05 * y);
  pts.push_back(pts[17]);
  pts.push_back(pts[300]);
  Result<spatial::Triangulation> t = spatial::Delaunay(pts, {}, {});
  ASSERT_TRUE(t.ok()) << t.status().message();
  EXPECT_EQ(t->duplicates, 2u);
  EXPECT_EQ(t->vertex_of[pts.size() - 1], 300u);
  EXPECT_EQ(BruteForceViolations(*t), 0u);
  EXPECT_EQ(spatial::CheckDelaunay(*t).bad_triangles, 0u);
  // 750 distinct points, 29 * 24 squares of two triangles: the whole hull.
  EXPECT_EQ(t->triangles.size(), size_t(2 * 29 * 24));
  EXPECT_GT(t->exact_incircle, 0u) << "cocircular points need the exact predicate";
  EXPECT_EQ(t->triangles.size(), CgalTriangles(*t).size());
}

TEST(Delaunay, LargeRandomSetsAgreeWithCgal) {
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(0, 200);
  std::vector<Eigen::Vector2d> pts(200'000);
  for (auto& p : pts) p = {u(rng), u(rng)};
  Result<spatial::Triangulation> t = spatial::Delaunay(pts, {}, {});
  ASSERT_TRUE(t.ok()) << t.status().message();
  const spatial::DelaunayCheck check = spatial::CheckDelaunay(*t);
  EXPECT_EQ(check.bad_triangles, 0u);
  EXPECT_EQ(check.empty_circle_violations, 0u);
  EXPECT_EQ(OurTriangles(*t), CgalTriangles(*t));
}

TEST(Delaunay, BadInputIsNamed) {
  std::vector<Eigen::Vector2d> line = {{0, 0}, {1, 1}, {2, 2}, {3, 3}};
  Result<spatial::Triangulation> t = spatial::Delaunay(line, {}, {});
  ASSERT_FALSE(t.ok());
  EXPECT_NE(t.status().message().find("collinear"), std::string::npos);
  std::vector<Eigen::Vector2d> nan = {{0, 0}, {1, 0}, {0, NAN}};
  t = spatial::Delaunay(nan, {}, {});
  ASSERT_FALSE(t.ok());
  EXPECT_NE(t.status().message().find("point 2"), std::string::npos);
  std::vector<Eigen::Vector2d> wide = {{0, 0}, {1e4, 0}, {0, 1}};
  t = spatial::Delaunay(wide, {}, {});
  ASSERT_FALSE(t.ok());
  EXPECT_NE(t.status().message().find("coarser"), std::string::npos);
  Interrupter stop;
  stop.is_cancelled = [] { return true; };
  std::vector<Eigen::Vector2d> many(100'000);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(0, 10);
  for (auto& p : many) p = {u(rng), u(rng)};
  EXPECT_EQ(spatial::Delaunay(many, {}, stop).status().code(), StatusCode::kCancelled);
}

}  // namespace
}  // namespace hazmap
