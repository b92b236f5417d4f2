#include "bench/planning_bench.h"

#include <CGAL/Delaunay_triangulation_2.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>

#include <random>

#include "processing/delaunay.h"

namespace hazmap::bench {
namespace {

using json = nlohmann::json;
using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Cgal = CGAL::Delaunay_triangulation_2<Kernel>;

// Ours and CGAL's on the same snapped points: times (median of repeats),
// our exact check, and CGAL's triangles checked by the same predicates.
Result<json> Compare(const std::string& name, const std::vector<Eigen::Vector2d>& input,
                     double resolution, int repeats, const Progress& say) {
  say(name + ": " + std::to_string(input.size()) + " points");
  DelaunayOptions options;
  options.resolution = resolution;
  std::vector<double> ours_s, cgal_s;
  Result<Triangulation> t = InvalidArgument("no run");
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = Clock::now();
    t = Delaunay(input, options, {});
    ours_s.push_back(Seconds(t0));
    if (!t.ok()) return t.status();
  }
  std::vector<Kernel::Point_2> pts;
  pts.reserve(t->points.size());
  for (const Eigen::Vector2d& p : t->points) pts.emplace_back(p.x(), p.y());
  size_t cgal_faces = 0, cgal_vertices = 0;
  uint64_t cgal_violations = 0;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = Clock::now();
    Cgal dt(pts.begin(), pts.end());  // spatially sorted insertion
    cgal_s.push_back(Seconds(t0));
    cgal_faces = dt.number_of_faces();
    cgal_vertices = dt.number_of_vertices();
    if (r + 1 < repeats) continue;
    // CGAL's triangles under our exact in-circle test: both must be Delaunay.
    Triangulation c;
    c.cells = t->cells;
    c.points = t->points;
    std::map<std::pair<double, double>, uint32_t> index;
    for (uint32_t i = 0; i < t->points.size(); ++i)
      if (t->vertex_of[i] == i) index[{t->points[i].x(), t->points[i].y()}] = i;
    std::map<Cgal::Face_handle, int32_t> face_index;
    for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) {
      face_index[f] = int32_t(c.triangles.size());
      std::array<uint32_t, 3> v;
      for (int i = 0; i < 3; ++i)
        v[i] = index.at({f->vertex(i)->point().x(), f->vertex(i)->point().y()});
      c.triangles.push_back(v);
    }
    for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) {
      std::array<int32_t, 3> n;
      for (int i = 0; i < 3; ++i) {
        const auto it = face_index.find(f->neighbor(i));
        n[i] = it == face_index.end() ? Triangulation::kHull : it->second;
      }
      c.neighbours.push_back(n);
    }
    const DelaunayCheck cc = CheckDelaunay(c);
    cgal_violations = cc.empty_circle_violations + cc.bad_triangles;
  }
  const DelaunayCheck check = CheckDelaunay(*t);
  const double ours = Median(ours_s), cgal = Median(cgal_s);
  return json{{"points", input.size()},
              {"distinct_points", input.size() - t->duplicates},
              {"triangles", t->triangles.size()},
              {"cgal_triangles", cgal_faces},
              {"cgal_vertices", cgal_vertices},
              {"empty_circle_violations", check.empty_circle_violations},
              {"bad_triangles", check.bad_triangles},
              {"cgal_violations_by_our_predicates", cgal_violations},
              {"exact_incircle_tests", t->exact_incircle},
              {"ours_s", ours},
              {"cgal_s", cgal},
              {"ours_to_cgal_time", ours / std::max(1e-12, cgal)}};
}

}  // namespace

Result<json> RunPlanningBench(const PlanningBenchOptions& o, const Progress& say) {
  if (o.random_points < 3 || o.repeats < 1)
    return InvalidArgument("planning: --points must be >= 3 and --repeats >= 1");
  json delaunay = json::array();
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> u(0, 1000);
  std::vector<Eigen::Vector2d> random(o.random_points);
  for (Eigen::Vector2d& p : random) p = {u(rng), u(rng)};
  Result<json> r = Compare("random", random, 1e-4, o.repeats, say);
  if (!r.ok()) return r.status();
  (*r)["name"] = "random, 1 km square";
  delaunay.push_back(*r);
  return json{{"delaunay", delaunay}};
}

}  // namespace hazmap::bench
