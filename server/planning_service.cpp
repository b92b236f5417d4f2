// PlanningService: validates, authorises (reader; Compartments also stores
// rows), calls Core on the work pool and maps the answers.
#include "hazmap/v1/planning.grpc.pb.h"
#include "server/rpc_support.h"
#include "server/services.h"

namespace hazmap::server {
namespace {

Eigen::Vector2d FromProto(const pb::Vec2& v) { return {v.x(), v.y()}; }
void ToProto(const Eigen::Vector2d& v, pb::Vec2* out) {
  out->set_x(v.x());
  out->set_y(v.y());
}

// Unset (0) fields keep the documented defaults.
pipeline::DeckPlanOptions DeckOptions(const pb::DeckSlice& d) {
  pipeline::DeckPlanOptions o;
  o.slice.floor_z_m = d.floor_z_m();
  if (d.slice_min_above_floor_m() != 0)
    o.slice.slice_min_above_floor_m = d.slice_min_above_floor_m();
  if (d.slice_max_above_floor_m() != 0)
    o.slice.slice_max_above_floor_m = d.slice_max_above_floor_m();
  if (d.cell_m() != 0) o.slice.cell_m = d.cell_m();
  return o;
}

Eigen::Isometry3d FromProto(const pb::TimedPose& p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = ::hazmap::server::FromProto(p.position_m());
  if (p.has_rotation()) {
    const pb::Quaternion& q = p.rotation();
    T.linear() = Eigen::Quaterniond(q.w(), q.x(), q.y(), q.z()).normalized().toRotationMatrix();
  }
  return T;
}

Result<planning::Envelope> EnvelopeFromProto(const pb::Envelope& e) {
  planning::Envelope out;
  switch (e.shape()) {
    case pb::Envelope::SPHERE:
      out.shape = planning::Envelope::Shape::kSphere;
      break;
    case pb::Envelope::CAPSULE:
      out.shape = planning::Envelope::Shape::kCapsule;
      break;
    case pb::Envelope::BOX:
      out.shape = planning::Envelope::Shape::kBox;
      break;
    default:
      return InvalidArgument("envelope.shape is SPHERE, CAPSULE or BOX");
  }
  out.radius_m = e.radius_m();
  out.length_m = e.length_m();
  out.half_extents_m = ::hazmap::server::FromProto(e.half_extents_m());
  return out;
}

class PlanningServiceImpl final : public pb::PlanningService::CallbackService {
 public:
  PlanningServiceImpl(Core& core, const TokenStore& tokens, WorkPool& pool)
      : core_(core), tokens_(tokens), pool_(pool) {}

  grpc::ServerUnaryReactor* Skeleton(grpc::CallbackServerContext* ctx,
                                     const pb::SkeletonRequest* req,
                                     pb::SkeletonResponse* resp) override {
    return Run(ctx, "Skeleton", Role::kReader, [=, this]() -> Status {
      Result<std::shared_ptr<const DeckView>> deck =
          core_.planning().Deck(req->session_id(), DeckOptions(req->deck()));
      if (!deck.ok()) return deck.status();
      const pipeline::DeckPlan& plan = (*deck)->plan;
      for (const planning::SkeletonNode& n : plan.skeleton.nodes) {
        pb::SkeletonNode* out = resp->add_nodes();
        ToProto(n.xy_m, out->mutable_xy_m());
        out->set_clearance_m(n.clearance_m);
      }
      for (const planning::SkeletonEdge& e : plan.skeleton.edges) {
        pb::SkeletonEdge* out = resp->add_edges();
        out->set_a(e.a);
        out->set_b(e.b);
        out->set_length_m(e.length_m);
        out->set_clearance_m(e.clearance_m);
      }
      resp->set_sites(plan.skeleton.sites);
      resp->set_triangles(plan.skeleton.triangles);
      resp->set_delaunay_s(plan.skeleton.delaunay_s);
      ToProto(plan.grid.origin_m, resp->mutable_grid_origin_m());
      resp->set_cell_m(plan.grid.cell_m);
      resp->set_grid_width(uint32_t(plan.grid.width));
      resp->set_grid_height(uint32_t(plan.grid.height));
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* Compartments(grpc::CallbackServerContext* ctx,
                                         const pb::CompartmentsRequest* req,
                                         pb::CompartmentsResponse* resp) override {
    return Run(ctx, "Compartments", Role::kReader, [=, this]() -> Status {
      pipeline::DeckPlanOptions o = DeckOptions(req->deck());
      if (req->max_opening_width_m() != 0)
        o.compartments.max_opening_width_m = req->max_opening_width_m();
      if (!(o.compartments.max_opening_width_m > 0))
        return InvalidArgument("max_opening_width_m must be > 0");
      HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const DeckView> deck,
                              core_.planning().Compartments(req->session_id(), o));
      resp->set_floor_z_m(o.slice.floor_z_m);
      for (const planning::DeckCompartment& c : deck->plan.compartments.compartments) {
        pb::Compartment* out = resp->add_compartments();
        out->set_id(c.id);
        out->set_area_m2(c.area_m2);
        ToProto(c.lo_m, out->mutable_min_m());
        ToProto(c.hi_m, out->mutable_max_m());
        ToProto(c.centroid_m, out->mutable_centroid_m());
        out->set_max_clearance_m(c.max_clearance_m);
      }
      for (const planning::DeckOpening& op : deck->plan.compartments.openings) {
        pb::Opening* out = resp->add_openings();
        out->set_id(op.id);
        ToProto(op.xy_m, out->mutable_xy_m());
        out->set_width_m(op.width_m);
        out->set_from(op.from);
        out->set_to(op.to);
      }
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* PlanPath(grpc::CallbackServerContext* ctx,
                                     const pb::PlanPathRequest* req,
                                     pb::PlanPathResponse* resp) override {
    return Run(ctx, "PlanPath", Role::kReader, [=, this]() -> Status {
      if (!req->has_start_m() || !req->has_goal_m())
        return InvalidArgument("give start_m and goal_m");
      planning::PathOptions o;
      if (req->clearance_m() != 0) o.clearance_m = req->clearance_m();
      o.smooth = !req->keep_route();
      if (req->has_goal_deck()) {
        HAZMAP_ASSIGN_OR_RETURN(
            planning::MultiDeckPath across,
            core_.planning().PlanPathAcrossDecks(
                req->session_id(), DeckOptions(req->deck()), DeckOptions(req->goal_deck()),
                FromProto(req->start_m()), FromProto(req->goal_m()), o));
        for (const Eigen::Vector3d& p : across.waypoints_m)
          ::hazmap::server::ToProto(p, resp->add_waypoints_3d_m());
        for (const Eigen::Vector2d& p : across.from_deck.waypoints_m)
          ToProto(p, resp->add_waypoints_m());
        for (const Eigen::Vector2d& p : across.to_deck.waypoints_m)
          ToProto(p, resp->add_waypoints_m());
        resp->set_length_m(across.length_m);
        resp->set_climb_length_m(across.climb_length_m);
        resp->set_min_clearance_m(
            std::min(across.from_deck.min_clearance_m, across.to_deck.min_clearance_m));
        resp->set_nodes_expanded(across.from_deck.nodes_expanded + across.to_deck.nodes_expanded);
        return Status::Ok();
      }
      Result<planning::PlannedPath> path =
          core_.planning().PlanPath(req->session_id(), DeckOptions(req->deck()),
                                    FromProto(req->start_m()), FromProto(req->goal_m()), o);
      if (!path.ok()) return path.status();
      for (const Eigen::Vector2d& p : path->waypoints_m) ToProto(p, resp->add_waypoints_m());
      for (const Eigen::Vector2d& p : path->route_m) ToProto(p, resp->add_route_m());
      resp->set_length_m(path->length_m);
      resp->set_min_clearance_m(path->min_clearance_m);
      resp->set_nodes_expanded(path->nodes_expanded);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* CheckTrajectory(grpc::CallbackServerContext* ctx,
                                            const pb::CheckTrajectoryRequest* req,
                                            pb::CheckTrajectoryResponse* resp) override {
    return Run(ctx, "CheckTrajectory", Role::kReader, [=, this]() -> Status {
      HAZMAP_ASSIGN_OR_RETURN(planning::Envelope envelope, EnvelopeFromProto(req->envelope()));
      if ((req->samples_size() > 0) == (req->chain_size() > 0))
        return InvalidArgument("give samples or a frame chain (with chain_times_s), not both");
      std::vector<planning::PoseSample> samples;
      if (req->samples_size() > 0) {
        for (const pb::TimedPose& p : req->samples()) samples.push_back({p.t_s(), FromProto(p)});
      } else {
        std::vector<planning::FrameLink> chain;
        for (const pb::FrameLink& l : req->chain()) {
          planning::FrameLink link{l.name(), {}};
          for (const pb::TimedPose& p : l.motion())
            link.T_parent_child.push_back({p.t_s(), FromProto(p)});
          chain.push_back(std::move(link));
        }
        const std::vector<double> times(req->chain_times_s().begin(), req->chain_times_s().end());
        Result<std::vector<planning::PoseSample>> composed =
            planning::ComposeFrameChain(chain, times);
        if (!composed.ok()) return composed.status();
        samples = std::move(composed).value();
      }
      planning::CollisionOptions o;
      if (req->safe_distance_m() != 0) o.safe_distance_m = req->safe_distance_m();
      if (req->horizon_s() != 0) o.horizon_s = req->horizon_s();
      Result<planning::TrajectoryCheck> check =
          core_.planning().CheckTrajectory(req->session_id(), envelope, samples, o);
      if (!check.ok()) return check.status();
      resp->set_clear(check->clear);
      resp->set_min_clearance_m(check->min_clearance_m);
      resp->set_min_sample(uint32_t(check->min_sample));
      for (const planning::CollisionWarning& w : check->warnings) {
        pb::CollisionWarning* out = resp->add_warnings();
        out->set_warn_s(w.warn_s);
        out->set_breach_s(w.breach_s);
        out->set_lead_s(w.lead_s);
        out->set_contact(!std::isnan(w.contact_s));
        if (!std::isnan(w.contact_s)) out->set_contact_s(w.contact_s);
        out->set_min_clearance_m(w.min_clearance_m);
        out->set_first_sample(uint32_t(w.first_sample));
        out->set_last_sample(uint32_t(w.last_sample));
      }
      if (req->per_sample())
        for (const planning::SampleClearance& s : check->samples) {
          pb::SampleClearance* out = resp->add_samples();
          out->set_t_s(s.t_s);
          out->set_clearance_m(s.clearance_m);
          ::hazmap::server::ToProto(s.nearest_m, out->mutable_nearest_m());
        }
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* CheckCut(grpc::CallbackServerContext* ctx,
                                     const pb::CheckCutRequest* req,
                                     pb::CheckCutResponse* resp) override {
    return Run(ctx, "CheckCut", Role::kReader, [=, this]() -> Status {
      CutPlan plan;
      for (const pb::Vec3& p : req->polyline_m())
        plan.polyline_m.push_back(::hazmap::server::FromProto(p));
      if (req->margin_m() != 0) plan.margin_m = req->margin_m();
      if (req->has_tool_side()) plan.tool_side = ::hazmap::server::FromProto(req->tool_side());
      if (req->tool_offset_m() != 0) plan.tool_offset_m = req->tool_offset_m();
      if (req->tool_radius_m() != 0) plan.tool_radius_m = req->tool_radius_m();
      plan.hazard_classes.assign(req->hazard_classes().begin(), req->hazard_classes().end());
      plan.gas_limit = req->gas_limit();
      HAZMAP_ASSIGN_OR_RETURN(CutReport report, core_.planning().CheckCut(req->session_id(), plan));
      resp->set_go(report.go);
      for (const std::string& r : report.reasons) resp->add_reasons(r);
      resp->set_length_m(report.length_m);
      resp->set_min_tool_clearance_m(report.min_tool_clearance_m);
      resp->set_samples(uint32_t(report.samples_m.size()));
      if (report.layer) {
        const LabelLayerView& layer = *report.layer;
        for (const fusion::LabelCount& c : report.classes) {
          pb::ClassCount* out = resp->add_classes();
          out->set_label(c.label);
          out->set_name(layer.ClassName(c.label));
          out->set_voxels(c.voxels);
          out->set_points(c.points);
          out->set_mean_confidence(c.confidence);
        }
        const fusion::LabelMap& map = layer.index->map();
        for (const fusion::LabelCount& c : report.instances) {
          if (c.instance == 0 || c.instance > map.instances.size()) continue;
          pb::LabelInstance* out = resp->add_instances();
          ::hazmap::server::ToProto(map.instances[c.instance - 1], layer, out);
          out->set_voxels_in_region(c.voxels);
        }
        for (uint16_t h : report.hazard_labels) resp->add_hazard_classes(layer.ClassName(h));
      }
      for (const GasSamples& g : report.gas) {
        pb::GasAlongCut* out = resp->add_gas();
        out->set_species(g.species);
        out->set_unit(g.unit);
        double sum = 0, peak = 0;
        for (float v : g.mean) {
          sum += v;
          peak = std::max(peak, double(v));
        }
        out->set_max_mean(peak);
        out->set_mean(g.mean.empty() ? 0.0 : sum / double(g.mean.size()));
      }
      return Status::Ok();
    });
  }

 private:
  template <typename Work>
  grpc::ServerUnaryReactor* Run(grpc::CallbackServerContext* ctx, const char* method, Role role,
                                Work work) {
    return RunOnPool(ctx, method, role, tokens_, pool_, work);
  }

  Core& core_;
  const TokenStore& tokens_;
  WorkPool& pool_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakePlanningService(Core& core, const TokenStore& tokens,
                                                   WorkPool& pool) {
  return std::make_unique<PlanningServiceImpl>(core, tokens, pool);
}

}  // namespace hazmap::server
