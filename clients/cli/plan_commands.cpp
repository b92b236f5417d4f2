#include "clients/cli/plan_commands.h"

#include <cmath>
#include <cstdio>
#include <set>
#include <string>
#include <vector>

#include "clients/cli/output.h"
#include "clients/cli/proto_output.h"
#include "ingest/session.h"

namespace hazmap::cli {

namespace pb = hazmap::v1;

struct PlanCommands {
  CLI::App* plan = nullptr;
  CLI::App* compartments = nullptr;
  CLI::App* skeleton = nullptr;
  CLI::App* path = nullptr;
  CLI::App* check = nullptr;
  std::string session_id;
  double floor_z_m = 0;
  double max_opening_m = 0;
  std::vector<double> from, to;
  double clearance_m = 0;
  std::optional<double> to_floor_z_m;
  std::string trajectory;
  std::vector<std::string> chain;
  double chain_step_s = 0.1;
  std::string shape = "sphere";
  double radius_m = 0.3, length_m = 0;
  std::vector<double> half_extents;
  double safe_m = 0, horizon_s = 0;
};

namespace {

pb::DeckSlice Deck(const PlanCommands& o) {
  pb::DeckSlice d;
  d.set_floor_z_m(o.floor_z_m);
  return d;
}

std::string Xy(const pb::Vec2& v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "(%.2f, %.2f)", v.x(), v.y());
  return buf;
}

int RunCompartments(const PlanCommands& o, client::Client& c) {
  pb::CompartmentsRequest req;
  req.set_session_id(o.session_id);
  *req.mutable_deck() = Deck(o);
  req.set_max_opening_width_m(o.max_opening_m);
  Result<pb::CompartmentsResponse> r = c.Compartments(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("deck at z %.2f m: %d compartments, %d openings (stored in the catalog)\n",
              r->floor_z_m(), r->compartments_size(), r->openings_size());
  for (const pb::Compartment& k : r->compartments())
    std::printf("  compartment %-3u %7.1f m²  %s..%s  centre %s  widest clearance %.2f m\n", k.id(),
                k.area_m2(), Xy(k.min_m()).c_str(), Xy(k.max_m()).c_str(),
                Xy(k.centroid_m()).c_str(), k.max_clearance_m());
  for (const pb::Opening& k : r->openings())
    std::printf("  opening %-3u %.2f m wide at %s between %u and %u\n", k.id(), k.width_m(),
                Xy(k.xy_m()).c_str(), k.from(), k.to());
  return 0;
}

int RunSkeleton(const PlanCommands& o, client::Client& c) {
  pb::SkeletonRequest req;
  req.set_session_id(o.session_id);
  *req.mutable_deck() = Deck(o);
  Result<pb::SkeletonResponse> r = c.Skeleton(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  double length = 0, widest = 0;
  for (const pb::SkeletonEdge& e : r->edges()) length += e.length_m();
  for (const pb::SkeletonNode& n : r->nodes()) widest = std::max(widest, n.clearance_m());
  std::printf(
      "skeleton of the deck at z %.2f m: %d nodes, %d edges, %.1f m long, widest clearance %.2f m\n"
      "  from %llu Delaunay sites (%llu triangles, %.3f s); grid %u x %u of %.2f m\n",
      o.floor_z_m, r->nodes_size(), r->edges_size(), length, widest,
      static_cast<unsigned long long>(r->sites()), static_cast<unsigned long long>(r->triangles()),
      r->delaunay_s(), r->grid_width(), r->grid_height(), r->cell_m());
  return 0;
}

int RunPath(const PlanCommands& o, client::Client& c) {
  pb::PlanPathRequest req;
  req.set_session_id(o.session_id);
  *req.mutable_deck() = Deck(o);
  req.mutable_start_m()->set_x(o.from[0]);
  req.mutable_start_m()->set_y(o.from[1]);
  req.mutable_goal_m()->set_x(o.to[0]);
  req.mutable_goal_m()->set_y(o.to[1]);
  req.set_clearance_m(o.clearance_m);
  if (o.to_floor_z_m) req.mutable_goal_deck()->set_floor_z_m(*o.to_floor_z_m);
  Result<pb::PlanPathResponse> r = c.PlanPath(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("path of %.2f m, least clearance %.2f m, %d guiding points:\n", r->length_m(),
              r->min_clearance_m(), r->waypoints_m_size());
  if (r->waypoints_3d_m_size() > 0) {
    std::printf("  across decks (climb %.2f m where the walk went):\n", r->climb_length_m());
    for (const pb::Vec3& p : r->waypoints_3d_m()) std::printf("  %s\n", Xyz(p).c_str());
    return 0;
  }
  for (const pb::Vec2& p : r->waypoints_m()) std::printf("  %s\n", Xy(p).c_str());
  return 0;
}

void SetPose(const StampedPose& p, pb::TimedPose* out) {
  out->set_t_s(p.stamp_s);
  const Eigen::Vector3d t = p.T_world_lidar.translation();
  out->mutable_position_m()->set_x(t.x());
  out->mutable_position_m()->set_y(t.y());
  out->mutable_position_m()->set_z(t.z());
  const Eigen::Quaterniond q(p.T_world_lidar.linear());
  out->mutable_rotation()->set_x(q.x());
  out->mutable_rotation()->set_y(q.y());
  out->mutable_rotation()->set_z(q.z());
  out->mutable_rotation()->set_w(q.w());
}

int RunCheck(const PlanCommands& o, client::Client& c) {
  pb::CheckTrajectoryRequest req;
  req.set_session_id(o.session_id);
  pb::Envelope* e = req.mutable_envelope();
  if (o.shape == "sphere") {
    e->set_shape(pb::Envelope::SPHERE);
  } else if (o.shape == "capsule") {
    e->set_shape(pb::Envelope::CAPSULE);
  } else if (o.shape == "box") {
    e->set_shape(pb::Envelope::BOX);
    if (o.half_extents.size() != 3)
      return Fail(InvalidArgument("plan check: a box needs --half-extents HX HY HZ (m)"));
    e->mutable_half_extents_m()->set_x(o.half_extents[0]);
    e->mutable_half_extents_m()->set_y(o.half_extents[1]);
    e->mutable_half_extents_m()->set_z(o.half_extents[2]);
  } else {
    return Fail(InvalidArgument("plan check: --shape is sphere, capsule or box"));
  }
  e->set_radius_m(o.radius_m);
  e->set_length_m(o.length_m);
  req.set_safe_distance_m(o.safe_m);
  req.set_horizon_s(o.horizon_s);
  if (o.trajectory.empty() == o.chain.empty())
    return Fail(InvalidArgument(
        "plan check: give --trajectory POSES.txt or --chain LINK.txt (repeat, world first)"));
  if (!o.trajectory.empty()) {
    Result<std::vector<StampedPose>> poses = ingest::ReadTumTrajectory(o.trajectory);
    if (!poses.ok()) return Fail(poses.status());
    for (const StampedPose& p : *poses) SetPose(p, req.add_samples());
  } else {
    double t0 = INFINITY, t1 = -INFINITY;
    for (const std::string& file : o.chain) {
      Result<std::vector<StampedPose>> poses = ingest::ReadTumTrajectory(file);
      if (!poses.ok()) return Fail(poses.status());
      pb::FrameLink* link = req.add_chain();
      link->set_name(file);
      for (const StampedPose& p : *poses) SetPose(p, link->add_motion());
      if (poses->size() > 1) {
        t0 = std::min(t0, poses->front().stamp_s);
        t1 = std::max(t1, poses->back().stamp_s);
      }
    }
    if (!std::isfinite(t0))
      return Fail(InvalidArgument("plan check: no link of the chain moves (all have one pose)"));
    for (double t = t0; t <= t1 + 1e-9; t += o.chain_step_s) req.add_chain_times_s(t);
  }
  Result<pb::CheckTrajectoryResponse> r = c.CheckTrajectory(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return r->clear() ? 0 : 2;
  }
  std::printf("%s: least clearance %.3f m (sample %u), %d warnings\n",
              r->clear() ? "CLEAR" : "WARNING", r->min_clearance_m(), r->min_sample(),
              r->warnings_size());
  for (const pb::CollisionWarning& w : r->warnings()) {
    std::printf(
        "  at t=%.2f s: closer than the safe distance from t=%.2f s (%.2f s ahead), least "
        "%.3f m",
        w.warn_s(), w.breach_s(), w.lead_s(), w.min_clearance_m());
    if (w.contact()) std::printf(", CONTACT at t=%.2f s", w.contact_s());
    std::printf("\n");
  }
  return r->clear() ? 0 : 2;
}

}  // namespace

std::shared_ptr<PlanCommands> AddPlanCommands(CLI::App& app) {
  auto o = std::make_shared<PlanCommands>();
  o->plan =
      app.add_subcommand("plan", "planning and safety: compartments, skeleton, paths, checks");
  o->plan->require_subcommand(1);
  o->plan->fallthrough();
  auto deck = [&](CLI::App* cmd) {
    cmd->add_option("--session", o->session_id)->required();
    cmd->add_option("--floor", o->floor_z_m, "the deck's floor height (world z, m)")->required();
  };
  o->compartments = o->plan->add_subcommand(
      "compartments", "a deck's compartments and the narrow openings between them");
  deck(o->compartments);
  o->compartments->add_option("--max-opening", o->max_opening_m,
                              "widest gap that counts as an opening (m; default 1.1)");
  o->skeleton = o->plan->add_subcommand("skeleton", "the deck's free-space skeleton");
  deck(o->skeleton);
  o->path = o->plan->add_subcommand("path", "a safe path across a deck");
  deck(o->path);
  o->path->add_option("--from", o->from, "x y (m)")->expected(2)->required();
  o->path->add_option("--to", o->to, "x y (m)")->expected(2)->required();
  o->path->add_option("--clearance", o->clearance_m, "kept from structure (m; default 0.3)");
  o->path->add_option("--to-floor", o->to_floor_z_m,
                      "the goal is on the deck at this floor height (through the walk's stairs)");
  o->check = o->plan->add_subcommand(
      "check", "collision warnings for a machine's trajectory (exit 2 when it comes too close)");
  o->check->add_option("--session", o->session_id)->required();
  o->check->add_option("--trajectory", o->trajectory,
                       "the machine's poses (TUM: t x y z qx qy qz qw)");
  o->check->add_option("--chain", o->chain,
                       "a frame chain, world first: one TUM file per link (one line = fixed)");
  o->check->add_option("--chain-step", o->chain_step_s, "s between chain samples")
      ->capture_default_str();
  o->check->add_option("--shape", o->shape, "sphere | capsule | box")->capture_default_str();
  o->check->add_option("--radius", o->radius_m, "sphere or capsule radius (m)")
      ->capture_default_str();
  o->check->add_option("--length", o->length_m, "capsule length along the machine's x (m)");
  o->check->add_option("--half-extents", o->half_extents, "box HX HY HZ (m)")->expected(3);
  o->check->add_option("--safe", o->safe_m, "safe distance (m; default 0.5)");
  o->check->add_option("--horizon", o->horizon_s, "warning look-ahead (s; default 3)");
  return o;
}

std::optional<int> RunPlanCommand(const PlanCommands& o, client::Client& c) {
  if (!*o.plan) return std::nullopt;
  if (*o.compartments) return RunCompartments(o, c);
  if (*o.skeleton) return RunSkeleton(o, c);
  if (*o.path) return RunPath(o, c);
  if (*o.check) return RunCheck(o, c);
  return std::nullopt;
}

}  // namespace hazmap::cli
