#include "bench/planning_bench.h"

#include <CGAL/Delaunay_triangulation_2.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>

#include <filesystem>
#include <map>
#include <random>

#include "clients/lib/client.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "pipeline/deck_planning.h"
#include "pipeline/map_render.h"
#include "pipeline/process_session.h"
#include "processing/planning/collision.h"
#include "processing/planning/path_planner.h"
#include "processing/spatial/delaunay.h"
#include "sim/truth.h"

namespace hazmap::bench {
namespace {

using json = nlohmann::json;
namespace pb = hazmap::v1;
using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Cgal = CGAL::Delaunay_triangulation_2<Kernel>;

// Ours and CGAL's on the same snapped points: times (median of repeats),
// our exact check, and CGAL's triangles checked by the same predicates.
Result<json> Compare(const std::string& name, const std::vector<Eigen::Vector2d>& input,
                     double resolution, int repeats, const Progress& say) {
  say(name + ": " + std::to_string(input.size()) + " points");
  spatial::DelaunayOptions options;
  options.resolution = resolution;
  std::vector<double> ours_s, cgal_s;
  Result<spatial::Triangulation> t = InvalidArgument("no run");
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = Clock::now();
    t = spatial::Delaunay(input, options, {});
    ours_s.push_back(Seconds(t0));
    if (!t.ok()) return t.status();
  }
  // CGAL gets the snapped points in grid units: integers, exact in double,
  // so both triangulate the very same points (in metres, origin + cells x
  // resolution rounds, and collinear cells may not stay collinear).
  std::vector<Kernel::Point_2> pts;
  pts.reserve(t->cells.size());
  for (const auto& c : t->cells) pts.emplace_back(double(c[0]), double(c[1]));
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
    spatial::Triangulation c;
    c.cells = t->cells;
    c.points = t->points;
    std::map<std::pair<double, double>, uint32_t> index;
    for (uint32_t i = 0; i < t->cells.size(); ++i)
      if (t->vertex_of[i] == i) index[{double(t->cells[i][0]), double(t->cells[i][1])}] = i;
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
        n[i] = it == face_index.end() ? spatial::Triangulation::kHull : it->second;
      }
      c.neighbours.push_back(n);
    }
    const spatial::DelaunayCheck cc = spatial::CheckDelaunay(c);
    cgal_violations = cc.empty_circle_violations + cc.bad_triangles;
  }
  const spatial::DelaunayCheck check = spatial::CheckDelaunay(*t);
  const double ours = Median(ours_s), cgal = Median(cgal_s);
  return json{{"points", input.size()},
              {"distinct_points", input.size() - t->duplicates},
              {"triangles", t->triangles.size()},
              {"cgal_triangles", cgal_faces},
              {"cgal_vertices", cgal_vertices},
              {"empty_circle_violations", check.empty_circle_violations},
              {"bad_triangles", check.bad_triangles},
              {"missing_points", check.missing_points},
              {"cgal_violations_by_our_predicates", cgal_violations},
              {"exact_incircle_tests", t->exact_incircle},
              {"ours_s", ours},
              {"cgal_s", cgal},
              {"ours_to_cgal_time", ours / std::max(1e-12, cgal)}};
}

// Distance in the plane from p to the structure of `scene` that crosses the
// z-range: boxes and horizontal cylinders by their footprint rectangle,
// vertical cylinders by their circle.
double TrueClearance(const sim::Scene& scene, const Eigen::Vector2d& p, double z_lo, double z_hi) {
  double best = INFINITY;
  for (const sim::Primitive& q : scene.primitives) {
    if (q.hi_m.z() < z_lo || q.lo_m.z() > z_hi) continue;
    const Eigen::Vector2d lo = q.lo_m.head<2>(), hi = q.hi_m.head<2>();
    if (q.shape == sim::Primitive::Shape::kCylinder && q.axis == 2) {
      const double r = 0.5 * std::min(hi.x() - lo.x(), hi.y() - lo.y());
      best = std::min(best, std::max(0.0, (p - 0.5 * (lo + hi)).norm() - r));
    } else {
      const Eigen::Vector2d d = (lo - p).cwiseMax(p - hi).cwiseMax(0.0);
      best = std::min(best, d.norm());
    }
  }
  return best;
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

  for (const std::string& pcd : o.real_pcds) {
    HAZMAP_ASSIGN_OR_RETURN(PointCloud cloud,
                            ingest::ReadPcd(pcd, std::filesystem::path(pcd).filename().string()));
    std::vector<Eigen::Vector2d> band;
    for (const Eigen::Vector3f& p : cloud.xyz_m)
      if (p.allFinite() && std::abs(p.z()) <= 0.5) band.emplace_back(p.x(), p.y());
    HAZMAP_ASSIGN_OR_RETURN(json real, Compare(pcd, band, 0.01, o.repeats, say));
    real["name"] = "real lidar frame " + std::filesystem::path(pcd).filename().string() +
                   ", |z| <= 0.5 m at 1 cm";
    delaunay.push_back(real);
  }
  if (!o.server.empty() && o.session_id.empty())
    return InvalidArgument("planning: --server needs --server-session (a session with a map)");
  if (o.sessions.size() != o.maps.size())
    return InvalidArgument("planning: give one --map per --session");
  json decks = json::array();
  uint64_t truth_total = 0, found_total = 0, detected_total = 0, false_total = 0;
  uint64_t paths_total = 0, paths_violating = 0;
  uint64_t tp = 0, tn = 0, fp = 0, fn = 0;
  std::vector<double> leads, contact_leads, check_ms, clearance_errors;
  json misjudged = json::array();
  for (size_t k = 0; k < o.sessions.size(); ++k) {
    HAZMAP_ASSIGN_OR_RETURN(sim::Truth truth, sim::LoadTruth(o.sessions[k]));
    Result<std::shared_ptr<const storage::PointGrid>> grid =
        storage::PointGrid::Open(std::filesystem::path(o.maps[k]) / pipeline::kPointsGrid);
    if (!grid.ok()) return grid.status();
    Result<std::vector<StampedPose>> walk =
        ingest::ReadTumTrajectory(std::filesystem::path(o.maps[k]) / pipeline::kRefinedTrajectory);
    if (!walk.ok()) return walk.status();
    say("structure distance field of " + o.maps[k]);
    const planning::StructureDistance field((*grid)->ReadAll(), o.field);
    // Compartments the walk entered: only openings between two of them can be
    // seen from both sides.
    std::vector<uint8_t> visited(truth.scene.compartments.size(), 0);
    for (const StampedPose& p : truth.trajectory) {
      const int c = truth.scene.CompartmentAt(p.T_world_lidar.translation());
      if (c >= 0) visited[size_t(c)] = 1;
    }
    // Decks: the floors of the truth's compartments.
    std::map<int, double> floors;
    for (const sim::Compartment& c : truth.scene.compartments)
      floors[c.deck] = floors.count(c.deck) ? std::min(floors[c.deck], c.lo_m.z()) : c.lo_m.z();
    for (const auto& [deck, floor_z] : floors) {
      // Only decks the walk went through.
      uint64_t frames_on_deck = 0;
      for (const StampedPose& p : truth.trajectory) {
        const double z = p.T_world_lidar.translation().z();
        frames_on_deck += z >= floor_z && z < floor_z + 2.9;
      }
      if (frames_on_deck < truth.trajectory.size() / 10) continue;
      pipeline::DeckPlanOptions po;
      po.slice.floor_z_m = floor_z;
      const std::string name = std::filesystem::path(o.sessions[k]).filename().string() + " deck " +
                               std::to_string(deck + 1);
      say(name + ": slice, skeleton, compartments");
      HAZMAP_ASSIGN_OR_RETURN(pipeline::DeckPlan plan, pipeline::PlanDeck(**grid, *walk, po, {}));
      // The deck's sites against CGAL too.
      std::vector<Eigen::Vector2d> sites;
      for (int y = 0; y < plan.grid.height; ++y)
        for (int x = 0; x < plan.grid.width; ++x)
          if (plan.grid.at(x, y) == planning::DeckGrid::kOccupied)
            sites.push_back(plan.grid.Center(x, y));
      HAZMAP_ASSIGN_OR_RETURN(json cmp,
                              Compare(name, sites, plan.grid.cell_m / 16, o.repeats, say));
      cmp["name"] = name + " structure cells";
      delaunay.push_back(cmp);
      // Doors and manholes on this deck, found within 0.5 m; a detection is
      // false when no true opening of any kind is within 0.6 m.
      const double deck_top = floor_z + 2.9;
      uint64_t truth_n = 0, found = 0, false_n = 0, unvisited = 0;
      json missed = json::array();
      for (const sim::Opening& t : truth.scene.openings) {
        if (t.kind != "door" && t.kind != "manhole") continue;
        if (t.center_m.z() < floor_z || t.center_m.z() > deck_top) continue;
        if (t.from < 0 || t.to < 0 || !visited[size_t(t.from)] || !visited[size_t(t.to)]) {
          ++unvisited;
          continue;
        }
        ++truth_n;
        bool hit = false;
        for (const planning::DeckOpening& d : plan.compartments.openings)
          hit = hit || (d.xy_m - t.center_m.head<2>()).norm() <= 0.5;
        found += hit;
        if (!hit) missed.push_back({t.kind, t.center_m.x(), t.center_m.y()});
      }
      json false_at = json::array();
      for (const planning::DeckOpening& d : plan.compartments.openings) {
        bool real = false;
        for (const sim::Opening& t : truth.scene.openings)
          real =
              real || (t.kind != "stair" && t.center_m.z() >= floor_z &&
                       t.center_m.z() <= deck_top && (d.xy_m - t.center_m.head<2>()).norm() <= 0.6);
        if (!real) {
          ++false_n;
          false_at.push_back({d.xy_m.x(), d.xy_m.y(), d.width_m});
        }
      }
      truth_total += truth_n;
      found_total += found;
      detected_total += plan.compartments.openings.size();
      false_total += false_n;
      // Paths between random well-clear free points, checked against the scene.
      const planning::ClearanceMap clearance = planning::ComputeClearance(plan.grid);
      std::vector<Eigen::Vector2d> ends;
      for (int y = 0; y < plan.grid.height; ++y)
        for (int x = 0; x < plan.grid.width; ++x)
          if (clearance.clearance_m[size_t(y) * size_t(plan.grid.width) + size_t(x)] >=
              o.path_clearance_m + 0.1)
            ends.push_back(plan.grid.Center(x, y));
      std::mt19937 pick(o.seed + uint32_t(k));
      uint64_t planned = 0, unreachable = 0, violating = 0;
      double worst_margin = INFINITY, path_ms_max = 0;
      std::vector<double> path_ms;
      for (int attempt = 0;
           attempt < 4 * o.paths_per_deck && planned < uint64_t(o.paths_per_deck) && !ends.empty();
           ++attempt) {
        const Eigen::Vector2d a = ends[pick() % ends.size()], b = ends[pick() % ends.size()];
        if ((a - b).norm() < 3) continue;
        planning::PathOptions popt;
        popt.clearance_m = o.path_clearance_m;
        const auto p0 = Clock::now();
        Result<planning::PlannedPath> path =
            planning::PlanPath(plan.grid, clearance, plan.skeleton, a, b, popt);
        path_ms.push_back(1e3 * Seconds(p0));
        if (!path.ok()) {
          ++unreachable;
          continue;
        }
        ++planned;
        double margin = INFINITY;
        for (size_t w = 1; w < path->waypoints_m.size(); ++w) {
          const Eigen::Vector2d u = path->waypoints_m[w - 1], v = path->waypoints_m[w];
          const int steps = std::max(1, int(std::ceil((v - u).norm() / 0.02)));
          for (int t = 0; t <= steps; ++t)
            margin =
                std::min(margin, TrueClearance(truth.scene, u + (v - u) * (double(t) / steps),
                                               plan.grid.slice_min_z_m, plan.grid.slice_max_z_m) -
                                     o.path_clearance_m);
        }
        worst_margin = std::min(worst_margin, margin);
        violating += margin < 0;
      }
      for (double ms : path_ms) path_ms_max = std::max(path_ms_max, ms);
      paths_total += planned;
      paths_violating += violating;
      // Trajectories of a sphere passing structure at designed distances,
      // judged against the scene's exact distances.
      {
        std::uniform_real_distribution<double> unit(0, 1);
        std::vector<Eigen::Vector2d> walls;
        for (int y = 1; y + 1 < plan.grid.height; ++y)
          for (int x = 1; x + 1 < plan.grid.width; ++x)
            if (plan.grid.at(x, y) == planning::DeckGrid::kOccupied &&
                (plan.grid.at(x + 1, y) == planning::DeckGrid::kFree ||
                 plan.grid.at(x - 1, y) == planning::DeckGrid::kFree ||
                 plan.grid.at(x, y + 1) == planning::DeckGrid::kFree ||
                 plan.grid.at(x, y - 1) == planning::DeckGrid::kFree))
              walls.push_back(plan.grid.Center(x, y));
        const double r = o.trajectory_radius_m, z = floor_z + 1.0, speed = o.trajectory_speed_mps;
        // Quotas by the truth: half too close (breaching no sooner than 2 s
        // in, so a warning can come in time), half clear.
        int close_made = 0, clear_made = 0;
        const int quota = o.trajectories_per_deck / 2;
        for (int attempt = 0; attempt < 200 * o.trajectories_per_deck &&
                              (close_made < quota || clear_made < quota) && !walls.empty();
             ++attempt) {
          const Eigen::Vector2d target = walls[pick() % walls.size()];
          const double a = 2 * M_PI * unit(pick);
          const Eigen::Vector2d u(std::cos(a), std::sin(a)), w(-u.y(), u.x());
          const double miss = close_made < quota && (clear_made >= quota || attempt % 2 == 0)
                                  ? -0.2 + unit(pick) * (o.safe_distance_m + 0.2)
                                  : o.safe_distance_m + unit(pick) * 0.6;
          Eigen::Vector2d closest = target + w * (r + miss + 0.5 * plan.grid.cell_m);
          if (plan.grid.StateAt(closest) != planning::DeckGrid::kFree)
            closest = target - w * (r + miss + 0.5 * plan.grid.cell_m);
          const Eigen::Vector2d start = closest - u * 2.5, end = closest + u * 1.0;
          if (plan.grid.StateAt(closest) != planning::DeckGrid::kFree ||
              clearance.At(start) < r + 0.3)
            continue;
          std::vector<planning::PoseSample> samples;
          std::optional<double> true_breach, true_contact;
          double true_min = INFINITY;
          const double length = (end - start).norm();
          for (double t = 0; t * speed <= length; t += 0.1) {
            planning::PoseSample ps;
            ps.t_s = t;
            const Eigen::Vector2d xy = start + u * (t * speed);
            ps.T_world_machine.translation() = Eigen::Vector3d(xy.x(), xy.y(), z);
            samples.push_back(ps);
            const std::optional<sim::Scene::Nearest> near =
                truth.scene.NearestSurface(ps.T_world_machine.translation(), 5.0);
            const double c = (near ? near->distance_m : 5.0) - r;
            true_min = std::min(true_min, c);
            if (!true_breach && c < o.safe_distance_m) true_breach = t;
            if (!true_contact && c <= 0) true_contact = t;
          }
          if (true_breach ? (close_made >= quota || *true_breach < 2.0) : clear_made >= quota)
            continue;
          (true_breach ? close_made : clear_made)++;
          planning::Envelope sphere;
          sphere.radius_m = r;
          planning::CollisionOptions copt;
          copt.safe_distance_m = o.safe_distance_m;
          copt.horizon_s = o.horizon_s;
          const auto c0 = Clock::now();
          Result<planning::TrajectoryCheck> check =
              planning::CheckTrajectory(field, sphere, samples, copt);
          check_ms.push_back(1e3 * Seconds(c0) / double(samples.size()) * 100.0);
          if (!check.ok()) return check.status();
          const bool truly = bool(true_breach), warned = !check->clear;
          (truly ? (warned ? tp : fn) : (warned ? fp : tn))++;
          if (truly && warned) {
            leads.push_back(*true_breach - check->warnings.front().warn_s);
            if (true_contact)
              contact_leads.push_back(*true_contact - check->warnings.front().warn_s);
          }
          clearance_errors.push_back(check->min_clearance_m - true_min);
          if (truly != warned)
            misjudged.push_back(
                {{"true_min_clearance_m", true_min},
                 {"map_min_clearance_m", check->min_clearance_m},
                 // How far the map's nearest structure is from any true surface.
                 {"map_nearest_off_true_surface_m",
                  truth.scene.NearestSurface(check->samples[check->min_sample].nearest_m, 1.0)
                      .value_or(sim::Scene::Nearest{1.0, 0})
                      .distance_m}});
        }
      }
      uint64_t true_rooms = 0;
      for (const sim::Compartment& c : truth.scene.compartments) true_rooms += c.deck == deck;
      if (!o.png_dir.empty()) {
        std::filesystem::create_directories(o.png_dir);
        const std::string png = (std::filesystem::path(o.png_dir) /
                                 (std::filesystem::path(o.sessions[k]).filename().string() +
                                  "_deck" + std::to_string(deck + 1) + ".png"))
                                    .string();
        Result<pipeline::RenderResult> drawn = pipeline::RenderDeck(plan, png, {});
        if (!drawn.ok()) return drawn.status();
      }
      decks.push_back({{"name", name},
                       {"floor_z_m", floor_z},
                       {"points_read", plan.points_read},
                       {"cells", plan.grid.cells.size()},
                       {"sites", plan.skeleton.sites},
                       {"skeleton_nodes", plan.skeleton.nodes.size()},
                       {"skeleton_edges", plan.skeleton.edges.size()},
                       {"pruned_edges", plan.skeleton.pruned_edges},
                       {"compartments", plan.compartments.compartments.size()},
                       {"true_compartments", true_rooms},
                       {"doors_and_manholes", truth_n},
                       {"doors_and_manholes_not_walked_through", unvisited},
                       {"found", found},
                       {"openings_detected", plan.compartments.openings.size()},
                       {"false_openings", false_n},
                       {"missed", missed},
                       {"false_at", false_at},
                       {"read_s", plan.read_s},
                       {"slice_s", plan.slice_s},
                       {"skeleton_s", plan.skeleton_s},
                       {"delaunay_s", plan.skeleton.delaunay_s},
                       {"compartments_s", plan.compartments_s},
                       {"paths_planned", planned},
                       {"paths_unreachable", unreachable},
                       {"paths_violating_clearance", violating},
                       {"paths_worst_true_margin_m", planned ? worst_margin : 0.0},
                       {"path_ms_median", Median(path_ms)},
                       {"path_ms_max", path_ms_max}});
    }
  }
  json openings = {
      {"doors_and_manholes", truth_total},
      {"found", found_total},
      {"recall", truth_total ? double(found_total) / double(truth_total) : 0.0},
      {"detected", detected_total},
      {"false", false_total},
      {"false_rate", detected_total ? double(false_total) / double(detected_total) : 0.0}};
  json paths = {{"clearance_m", o.path_clearance_m},
                {"planned", paths_total},
                {"violating_clearance", paths_violating}};
  json rpc;
  if (!o.server.empty()) {
    client::ClientOptions co;
    co.server = o.server;
    co.token = o.token;
    client::Client c(co);
    HAZMAP_ASSIGN_OR_RETURN(pb::Session session, c.GetSession(o.session_id));
    const pb::Vec3 &lo = session.map().bounds_min_m(), &hi = session.map().bounds_max_m();
    std::uniform_real_distribution<double> u(0, 1);
    auto trajectory = [&](std::mt19937& g) {
      pb::CheckTrajectoryRequest req;
      req.set_session_id(o.session_id);
      req.mutable_envelope()->set_radius_m(o.trajectory_radius_m);
      Eigen::Vector3d p(lo.x() + u(g) * (hi.x() - lo.x()), lo.y() + u(g) * (hi.y() - lo.y()),
                        lo.z() + u(g) * (hi.z() - lo.z()));
      const double a = 2 * M_PI * u(g);
      const Eigen::Vector3d v(o.trajectory_speed_mps * std::cos(a),
                              o.trajectory_speed_mps * std::sin(a), 0);
      for (int i = 0; i < 100; ++i) {
        pb::TimedPose* s = req.add_samples();
        s->set_t_s(0.1 * i);
        const Eigen::Vector3d q = p + v * (0.1 * i);
        s->mutable_position_m()->set_x(q.x());
        s->mutable_position_m()->set_y(q.y());
        s->mutable_position_m()->set_z(q.z());
      }
      return req;
    };
    std::mt19937 g(o.seed);
    say("CheckTrajectory through gRPC: the first call builds the distance field");
    const auto f0 = Clock::now();
    Result<pb::CheckTrajectoryResponse> first = c.CheckTrajectory(trajectory(g));
    if (!first.ok()) return first.status();
    const double first_s = Seconds(f0);
    std::vector<double> ms;
    uint64_t warned = 0;
    for (int i = 0; i < o.rpc_calls; ++i) {
      const pb::CheckTrajectoryRequest req = trajectory(g);
      const auto t0 = Clock::now();
      Result<pb::CheckTrajectoryResponse> r = c.CheckTrajectory(req);
      ms.push_back(1e3 * Seconds(t0));
      if (!r.ok()) return r.status();
      warned += !r->clear();
    }
    rpc = {{"server", o.server},
           {"session", o.session_id},
           {"map_points", session.map().point_count()},
           {"calls", o.rpc_calls},
           {"samples_per_call", 100},
           {"first_call_s", first_s},
           {"p50_ms", Quantile(ms, 0.5)},
           {"p99_ms", Quantile(ms, 0.99)},
           {"max_ms", Quantile(ms, 1.0)},
           {"warned", warned}};
  }
  const uint64_t judged = tp + tn + fp + fn;
  json collisions = {
      {"trajectories", judged},
      {"too_close", tp + fn},
      {"true_positives", tp},
      {"true_negatives", tn},
      {"false_positives", fp},
      {"false_negatives", fn},
      {"accuracy", judged ? double(tp + tn) / double(judged) : 0.0},
      {"false_alarm_rate", fp + tn ? double(fp) / double(fp + tn) : 0.0},
      {"false_share_of_warnings", fp + tp ? double(fp) / double(fp + tp) : 0.0},
      {"lead_s_min", leads.empty() ? 0.0 : *std::min_element(leads.begin(), leads.end())},
      {"lead_s_median", Median(leads)},
      {"contact_lead_s_min",
       contact_leads.empty() ? 0.0 : *std::min_element(contact_leads.begin(), contact_leads.end())},
      {"contact_lead_s_median", Median(contact_leads)},
      {"check_ms_per_100_samples_p50", Quantile(check_ms, 0.5)},
      {"check_ms_per_100_samples_p99", Quantile(check_ms, 0.99)},
      {"safe_distance_m", o.safe_distance_m},
      {"horizon_s", o.horizon_s},
      {"radius_m", o.trajectory_radius_m},
      {"speed_mps", o.trajectory_speed_mps},
      // The map's least clearance of each pass less the true one: its bias
      // and spread decide how many passes near the safe distance are misjudged.
      {"clearance_error_m",
       {{"median", Median(clearance_errors)},
        {"p05", Quantile(clearance_errors, 0.05)},
        {"p95", Quantile(clearance_errors, 0.95)}}},
      {"misjudged", misjudged}};
  return json{{"delaunay", delaunay}, {"decks", decks},           {"openings", openings},
              {"paths", paths},       {"collisions", collisions}, {"check_trajectory_rpc", rpc}};
}

}  // namespace hazmap::bench
