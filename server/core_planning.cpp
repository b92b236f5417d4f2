// Core's planning queries: deck plans, compartments, paths, trajectory and
// cut checks over a session's map and layers.
#include <cstdio>
#include <map>

#include "processing/ihm/hazard_materials.h"
#include "server/core.h"

namespace hazmap::server {
namespace {

std::string DeckKey(const std::string& session_id, const pipeline::DeckPlanOptions& o) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "/%.4f/%.4f/%.4f/%.4f/%.4f/%.4f", o.slice.floor_z_m,
                o.slice.slice_min_above_floor_m, o.slice.slice_max_above_floor_m, o.slice.cell_m,
                o.skeleton.clearance_m, o.compartments.max_opening_width_m);
  return session_id + buf;
}

std::string Xyz(const Eigen::Vector3d& p) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "(%.2f, %.2f, %.2f)", p.x(), p.y(), p.z());
  return buf;
}

}  // namespace

Result<std::shared_ptr<const DeckView>> Core::Deck(const std::string& session_id,
                                                   const pipeline::DeckPlanOptions& options) {
  const std::string key = DeckKey(session_id, options);
  {
    std::lock_guard lock(maps_mu_);
    if (auto hit = LruFind(decks_, key)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_->GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, OpenMap(session));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> walk, Walk(session_id));
  Result<pipeline::DeckPlan> plan = pipeline::PlanDeck(*grid, walk, options, {});
  if (!plan.ok()) return plan.status();
  auto view = std::make_shared<DeckView>();
  view->plan = std::move(plan).value();
  view->clearance = planning::ComputeClearance(view->plan.grid);
  std::lock_guard lock(maps_mu_);
  LruPut(decks_, key, std::shared_ptr<const DeckView>(view), options_.deck_cache_size);
  return std::shared_ptr<const DeckView>(view);
}

Result<std::shared_ptr<const DeckView>> Core::Compartments(
    const std::string& session_id, const pipeline::DeckPlanOptions& options) {
  Result<std::shared_ptr<const DeckView>> deck = Deck(session_id, options);
  if (!deck.ok()) return deck.status();
  HAZMAP_RETURN_IF_ERROR(
      catalog_->PutDeck(session_id, options.slice.floor_z_m, (*deck)->plan.compartments));
  return deck;
}

Result<planning::PlannedPath> Core::PlanPath(const std::string& session_id,
                                             const pipeline::DeckPlanOptions& deck_options,
                                             const Eigen::Vector2d& start,
                                             const Eigen::Vector2d& goal,
                                             const planning::PathOptions& options) {
  if (!start.allFinite() || !goal.allFinite())
    return InvalidArgument("plan path: start and goal must be finite");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const DeckView> deck, Deck(session_id, deck_options));
  return planning::PlanPath(deck->plan.grid, deck->clearance, deck->plan.skeleton, start, goal,
                            options);
}

Result<std::vector<StampedPose>> Core::Walk(const std::string& session_id) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::FrameRecord> frames,
                          catalog_->ListFrames(session_id));
  HAZMAP_ASSIGN_OR_RETURN(pipeline::SessionPoses poses,
                          pipeline::LoadSessionPoses(dir_.session_raw(session_id), frames,
                                                     dir_.session_map(session_id)));
  return poses.trajectory->poses();
}

Result<planning::MultiDeckPath> Core::PlanPathAcrossDecks(const std::string& session_id,
                                                          const pipeline::DeckPlanOptions& from,
                                                          const pipeline::DeckPlanOptions& to,
                                                          const Eigen::Vector2d& start,
                                                          const Eigen::Vector2d& goal,
                                                          const planning::PathOptions& options) {
  if (!start.allFinite() || !goal.allFinite())
    return InvalidArgument("plan path: start and goal must be finite");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const DeckView> a, Deck(session_id, from));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const DeckView> b, Deck(session_id, to));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> walk, Walk(session_id));
  return planning::PlanAcrossDecks({&a->plan.grid, &a->clearance, &a->plan.skeleton},
                                   {&b->plan.grid, &b->clearance, &b->plan.skeleton}, walk, start,
                                   goal, options);
}

Result<std::shared_ptr<const planning::StructureDistance>> Core::OpenStructure(
    const std::string& session_id) {
  {
    std::lock_guard lock(maps_mu_);
    if (auto hit = LruFind(structure_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_->GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, OpenMap(session));
  PointCloud xyz;
  const Region all =
      *Region::FromAxisAligned({Eigen::Vector3d::Constant(-1e7), Eigen::Vector3d::Constant(1e7)});
  grid->VisitRegion(all, 1 << 16, UINT64_MAX, [&](const PointCloud& chunk) {
    xyz.xyz_m.insert(xyz.xyz_m.end(), chunk.xyz_m.begin(), chunk.xyz_m.end());
    return true;
  });
  auto field = std::make_shared<const planning::StructureDistance>(
      xyz, planning::StructureDistanceOptions{});
  std::lock_guard lock(maps_mu_);
  LruPut(structure_, session_id, field, options_.map_cache_size);
  return field;
}

Result<planning::TrajectoryCheck> Core::CheckTrajectory(
    const std::string& session_id, const planning::Envelope& envelope,
    const std::vector<planning::PoseSample>& samples, const planning::CollisionOptions& options) {
  if (samples.size() > options_.max_trajectory_samples)
    return ResourceExhausted(std::to_string(samples.size()) +
                             " trajectory samples in one call; the server's limit is " +
                             std::to_string(options_.max_trajectory_samples));
  for (size_t i = 0; i < samples.size(); ++i)
    if (!samples[i].T_world_machine.matrix().allFinite())
      return InvalidArgument("trajectory sample " + std::to_string(i) + " is not finite");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const planning::StructureDistance> field,
                          OpenStructure(session_id));
  return planning::CheckTrajectory(*field, envelope, samples, options);
}

Result<CutReport> Core::CheckCut(const std::string& session_id, const CutPlan& plan) {
  if (plan.polyline_m.size() < 2)
    return InvalidArgument("cut: the polyline needs two points or more");
  for (size_t i = 0; i < plan.polyline_m.size(); ++i)
    if (!plan.polyline_m[i].allFinite())
      return InvalidArgument("cut: polyline point " + std::to_string(i) + " is not finite");
  if (!(plan.margin_m > 0) || !(plan.sample_step_m > 0) || !(plan.tool_offset_m >= 0) ||
      !(plan.tool_radius_m >= 0) || !(plan.tool_side.norm() > 0) || !(plan.gas_limit >= 0))
    return InvalidArgument(
        "cut: need margin_m > 0, sample_step_m > 0, tool_offset_m >= 0, tool_radius_m >= 0, "
        "gas_limit >= 0 and a non-zero tool_side");
  CutReport out;
  for (size_t i = 1; i < plan.polyline_m.size(); ++i) {
    const Eigen::Vector3d a = plan.polyline_m[i - 1], b = plan.polyline_m[i];
    const double len = (b - a).norm();
    out.length_m += len;
    const int steps = std::max(1, int(std::ceil(len / plan.sample_step_m)));
    for (int k = i == 1 ? 0 : 1; k <= steps; ++k)
      out.samples_m.push_back(a + (b - a) * (double(k) / steps));
  }
  if (out.samples_m.size() > options_.max_gas_samples)
    return ResourceExhausted("cut: " + std::to_string(out.samples_m.size()) +
                             " samples; use a coarser sample_step_m");

  // The tool's clearance along the cut.
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const planning::StructureDistance> field,
                          OpenStructure(session_id));
  const Eigen::Vector3d side = plan.tool_side.normalized();
  size_t worst = 0;
  for (size_t i = 0; i < out.samples_m.size(); ++i) {
    const double c =
        field->Distance(out.samples_m[i] + side * plan.tool_offset_m) - plan.tool_radius_m;
    out.tool_clearance_m.push_back(c);
    if (c < out.min_tool_clearance_m) {
      out.min_tool_clearance_m = c;
      worst = i;
    }
  }
  if (out.min_tool_clearance_m < 0) {
    out.go = false;
    out.reasons.push_back("the tool (radius " + std::to_string(plan.tool_radius_m) +
                          " m) meets structure near " + Xyz(out.samples_m[worst]) + ": clearance " +
                          std::to_string(out.min_tool_clearance_m) + " m");
  }

  // Labels within the margin: an oriented box around each segment.
  Result<std::shared_ptr<const LabelLayerView>> layer = OpenLabels(session_id);
  if (!layer.ok()) {
    if (layer.status().code() != StatusCode::kFailedPrecondition) return layer.status();
    out.go = false;
    out.reasons.push_back("hazards unknown: " + layer.status().message());
  } else {
    out.layer = *layer;
    if (plan.hazard_classes.empty()) {
      for (const std::string& name : ihm::HazardSightingClasses())
        if (Result<uint16_t> id = ResolveClass(**layer, name); id.ok())
          out.hazard_labels.push_back(*id);
    } else {
      for (const std::string& name : plan.hazard_classes) {
        HAZMAP_ASSIGN_OR_RETURN(uint16_t id, ResolveClass(**layer, name));
        out.hazard_labels.push_back(id);
      }
    }
    std::map<uint16_t, fusion::LabelCount> classes;
    std::map<std::pair<uint32_t, uint16_t>, fusion::LabelCount> instances;
    for (size_t i = 1; i < plan.polyline_m.size(); ++i) {
      const Eigen::Vector3d a = plan.polyline_m[i - 1], b = plan.polyline_m[i];
      if ((b - a).norm() < 1e-9) continue;
      HAZMAP_ASSIGN_OR_RETURN(
          Region box,
          Region::FromOriented(
              {0.5 * (a + b),
               Eigen::Vector3d(0.5 * (b - a).norm() + plan.margin_m, plan.margin_m, plan.margin_m),
               Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitX(), b - a)}));
      const fusion::LabelQueryResult q = (*layer)->index->Query(box, {});
      for (const fusion::LabelCount& c : q.classes) {
        fusion::LabelCount& t = classes[c.label];
        t.confidence = (t.confidence * double(t.points) + c.confidence * double(c.points)) /
                       std::max<double>(1, double(t.points + c.points));
        t.label = c.label;
        t.voxels += c.voxels;
        t.points += c.points;
      }
      for (const fusion::LabelCount& c : q.instances) {
        fusion::LabelCount& t = instances[{c.instance, c.label}];
        t.label = c.label;
        t.instance = c.instance;
        t.voxels += c.voxels;
        t.points += c.points;
        t.confidence = c.confidence;
      }
    }
    for (const auto& [label, c] : classes) out.classes.push_back(c);
    for (const auto& [key, c] : instances) out.instances.push_back(c);
    for (uint16_t h : out.hazard_labels) {
      const auto it = classes.find(h);
      if (it == classes.end()) continue;
      std::string ids;
      for (const fusion::LabelCount& c : out.instances)
        if (c.label == h && c.instance != 0)
          ids += (ids.empty() ? " #" : ", #") + std::to_string(c.instance);
      out.go = false;
      out.reasons.push_back((*layer)->ClassName(h) + " within " + std::to_string(plan.margin_m) +
                            " m: " + std::to_string(it->second.voxels) + " voxels" +
                            (ids.empty() ? "" : " (instances" + ids + ")"));
    }
  }

  // Gas along the cut.
  Result<std::vector<GasSamples>> gas = SampleGas(session_id, {}, out.samples_m);
  if (gas.ok()) {
    out.gas = std::move(gas).value();
    for (const GasSamples& g : out.gas) {
      const auto peak = std::max_element(g.mean.begin(), g.mean.end());
      if (plan.gas_limit > 0 && peak != g.mean.end() && *peak > plan.gas_limit) {
        out.go = false;
        out.reasons.push_back(g.species + " reaches " + std::to_string(*peak) + " " + g.unit +
                              " near " + Xyz(out.samples_m[size_t(peak - g.mean.begin())]) +
                              ", over the limit " + std::to_string(plan.gas_limit));
      }
    }
  } else if (gas.status().code() != StatusCode::kFailedPrecondition) {
    return gas.status();
  } else if (plan.gas_limit > 0) {
    out.go = false;
    out.reasons.push_back("gas unknown: " + gas.status().message());
  }
  return out;
}

}  // namespace hazmap::server
