#include "server/planning_queries.h"

#include <cstdio>
#include <map>

#include "processing/ihm/hazard_materials.h"

namespace hazmap::server {
namespace {

std::string Xyz(const Eigen::Vector3d& p) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "(%.2f, %.2f, %.2f)", p.x(), p.y(), p.z());
  return buf;
}

}  // namespace

PlanningQueries::PlanningQueries(const CoreOptions& options, storage::Catalog& catalog,
                                 MapCache& cache, MapQueries& maps)
    : options_(options), catalog_(catalog), cache_(cache), maps_(maps) {}

Result<std::shared_ptr<const DeckView>> PlanningQueries::Deck(
    const std::string& session_id, const pipeline::DeckPlanOptions& options) {
  return cache_.Deck(session_id, options);
}

Result<std::shared_ptr<const DeckView>> PlanningQueries::Compartments(
    const std::string& session_id, const pipeline::DeckPlanOptions& options) {
  Result<std::shared_ptr<const DeckView>> deck = cache_.Deck(session_id, options);
  if (!deck.ok()) return deck.status();
  HAZMAP_RETURN_IF_ERROR(
      catalog_.PutDeck(session_id, options.slice.floor_z_m, (*deck)->plan.compartments));
  return deck;
}

Result<planning::PlannedPath> PlanningQueries::PlanPath(
    const std::string& session_id, const pipeline::DeckPlanOptions& deck_options,
    const Eigen::Vector2d& start, const Eigen::Vector2d& goal,
    const planning::PathOptions& options) {
  if (!start.allFinite() || !goal.allFinite())
    return InvalidArgument("plan path: start and goal must be finite");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const DeckView> deck,
                          cache_.Deck(session_id, deck_options));
  return planning::PlanPath(deck->plan.grid, deck->clearance, deck->plan.skeleton, start, goal,
                            options);
}

Result<planning::MultiDeckPath> PlanningQueries::PlanPathAcrossDecks(
    const std::string& session_id, const pipeline::DeckPlanOptions& from,
    const pipeline::DeckPlanOptions& to, const Eigen::Vector2d& start, const Eigen::Vector2d& goal,
    const planning::PathOptions& options) {
  if (!start.allFinite() || !goal.allFinite())
    return InvalidArgument("plan path: start and goal must be finite");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const DeckView> a, cache_.Deck(session_id, from));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const DeckView> b, cache_.Deck(session_id, to));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> walk, cache_.Walk(session_id));
  return planning::PlanAcrossDecks({&a->plan.grid, &a->clearance, &a->plan.skeleton},
                                   {&b->plan.grid, &b->clearance, &b->plan.skeleton}, walk, start,
                                   goal, options);
}

Result<planning::TrajectoryCheck> PlanningQueries::CheckTrajectory(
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
                          cache_.Structure(session_id));
  return planning::CheckTrajectory(*field, envelope, samples, options);
}

Result<CutReport> PlanningQueries::CheckCut(const std::string& session_id, const CutPlan& plan) {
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
                          cache_.Structure(session_id));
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
  Result<std::shared_ptr<const LabelLayerView>> layer = cache_.Labels(session_id);
  if (!layer.ok()) {
    if (layer.status().code() != StatusCode::kFailedPrecondition) return layer.status();
    out.go = false;
    out.reasons.push_back("hazards unknown: " + layer.status().message());
  } else {
    out.layer = *layer;
    if (plan.hazard_classes.empty()) {
      for (const std::string& name : ihm::HazardSightingClasses())
        if (Result<uint16_t> id = maps_.ResolveClass(**layer, name); id.ok())
          out.hazard_labels.push_back(*id);
    } else {
      for (const std::string& name : plan.hazard_classes) {
        HAZMAP_ASSIGN_OR_RETURN(uint16_t id, maps_.ResolveClass(**layer, name));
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
  Result<std::vector<GasSamples>> gas = maps_.SampleGas(session_id, {}, out.samples_m);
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
