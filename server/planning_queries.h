// Planning queries: deck plans, compartments, safe paths, trajectory and cut
// checks over a session's map and layers. No RPC.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "server/map_queries.h"

namespace hazmap::server {

// A planned cut: a polyline on a surface, what must stay clear around it.
struct CutPlan {
  std::vector<Eigen::Vector3d> polyline_m;  // >= 2 points
  double margin_m = 0.3;                    // hazards and gas this near count
  // The tool stands off the surface towards tool_side (unit, world) by
  // tool_offset_m; structure nearer its centre than tool_radius_m is in the way.
  Eigen::Vector3d tool_side = Eigen::Vector3d::UnitZ();
  double tool_offset_m = 0.15;
  double tool_radius_m = 0.1;
  // Classes whose presence within the margin stops the cut (names or ids);
  // empty = the usual suspects of an IHM: insulation, gaskets and flanges,
  // coatings, cable trays, electrical panels (asbestos, PCB, heavy metals).
  std::vector<std::string> hazard_classes;
  double gas_limit = 0;  // mean concentration along the cut that stops it; 0 = none
  double sample_step_m = 0.05;
};

struct CutReport {
  std::shared_ptr<const LabelLayerView> layer;  // null when the session has no label layer
  std::vector<fusion::LabelCount> classes;      // within the margin
  std::vector<fusion::LabelCount> instances;    // within the margin, voxels summed per segment
  std::vector<uint16_t> hazard_labels;          // the hazard classes asked, resolved
  std::vector<GasSamples> gas;                  // along the cut, per sample
  std::vector<Eigen::Vector3d> samples_m;       // the cut's sample points
  std::vector<double> tool_clearance_m;         // per sample
  double length_m = 0;
  double min_tool_clearance_m = INFINITY;
  bool go = true;
  std::vector<std::string> reasons;  // why not, in words
};

class PlanningQueries {
 public:
  PlanningQueries(const CoreOptions& options, storage::Catalog& catalog, MapCache& cache,
                  MapQueries& maps);

  // A deck is its floor height and slice.
  Result<std::shared_ptr<const DeckView>> Deck(const std::string& session_id,
                                               const pipeline::DeckPlanOptions& options);
  // Deck, and its compartments and openings stored in the catalog.
  Result<std::shared_ptr<const DeckView>> Compartments(const std::string& session_id,
                                                       const pipeline::DeckPlanOptions& options);
  Result<planning::PlannedPath> PlanPath(const std::string& session_id,
                                         const pipeline::DeckPlanOptions& deck,
                                         const Eigen::Vector2d& start_m,
                                         const Eigen::Vector2d& goal_m,
                                         const planning::PathOptions& options);
  // The goal on another deck, through where the walk went between them.
  Result<planning::MultiDeckPath> PlanPathAcrossDecks(const std::string& session_id,
                                                      const pipeline::DeckPlanOptions& from,
                                                      const pipeline::DeckPlanOptions& to,
                                                      const Eigen::Vector2d& start_m,
                                                      const Eigen::Vector2d& goal_m,
                                                      const planning::PathOptions& options);
  Result<planning::TrajectoryCheck> CheckTrajectory(
      const std::string& session_id, const planning::Envelope& envelope,
      const std::vector<planning::PoseSample>& samples, const planning::CollisionOptions& options);
  Result<CutReport> CheckCut(const std::string& session_id, const CutPlan& plan);

 private:
  const CoreOptions& options_;
  storage::Catalog& catalog_;
  MapCache& cache_;
  MapQueries& maps_;
};

}  // namespace hazmap::server
