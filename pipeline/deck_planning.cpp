#include "pipeline/deck_planning.h"

#include <chrono>

namespace hazmap::pipeline {
namespace {

double Since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

Result<PointCloud> ReadDeckPoints(const storage::PointGrid& points,
                                  const planning::DeckSliceOptions& slice) {
  HAZMAP_RETURN_IF_ERROR(slice.Validate());
  double z_lo, z_hi;
  planning::DeckSliceZRange(slice, &z_lo, &z_hi);
  HAZMAP_ASSIGN_OR_RETURN(Region band,
                          Region::FromAxisAligned({{-1e7, -1e7, z_lo}, {1e7, 1e7, z_hi}}));
  PointCloud out;
  points.VisitRegion(band, 1 << 16, UINT64_MAX, [&](const PointCloud& chunk) {
    out.xyz_m.insert(out.xyz_m.end(), chunk.xyz_m.begin(), chunk.xyz_m.end());
    return true;
  });
  return out;
}

Status DeckPlanOptions::Validate() const {
  HAZMAP_RETURN_IF_ERROR(slice.Validate());
  return skeleton.Validate();
}

Result<DeckPlan> PlanDeck(const storage::PointGrid& points, const std::vector<StampedPose>& walk,
                          const DeckPlanOptions& o, const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  DeckPlan plan;
  auto t0 = std::chrono::steady_clock::now();
  HAZMAP_ASSIGN_OR_RETURN(PointCloud deck_points, ReadDeckPoints(points, o.slice));
  const PointCloud& deck = deck_points;
  plan.points_read = deck.size();
  plan.read_s = Since(t0);
  t0 = std::chrono::steady_clock::now();
  // The rig's positions over this deck's floor, below its deckhead.
  std::vector<Eigen::Vector2d> walk_xy;
  for (const StampedPose& p : walk) {
    const Eigen::Vector3d t = p.T_world_lidar.translation();
    if (t.z() > o.slice.floor_z_m && t.z() < o.slice.floor_z_m + o.slice.overhead_max_above_floor_m)
      walk_xy.push_back(t.head<2>());
  }
  Result<planning::DeckGrid> grid = planning::SliceDeck(deck, walk_xy, o.slice);
  if (!grid.ok()) return grid.status();
  plan.grid = std::move(grid).value();
  plan.slice_s = Since(t0);
  t0 = std::chrono::steady_clock::now();
  Result<planning::Skeleton> skeleton = planning::BuildSkeleton(plan.grid, o.skeleton, interrupter);
  if (!skeleton.ok()) return skeleton.status();
  plan.skeleton = std::move(skeleton).value();
  plan.skeleton_s = Since(t0);
  t0 = std::chrono::steady_clock::now();
  plan.compartments = planning::FindCompartments(plan.grid, plan.skeleton, o.compartments);
  plan.compartments_s = Since(t0);
  return plan;
}

}  // namespace hazmap::pipeline
