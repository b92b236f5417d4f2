// A deck of a stored map for planning: its slice as an occupancy grid, the
// free-space skeleton and the compartments and openings found on it.
#pragma once

#include <filesystem>
#include <vector>

#include "processing/core/status.h"
#include "processing/planning/compartments.h"
#include "processing/planning/deck_slice.h"
#include "processing/planning/skeleton.h"
#include "storage/point_grid.h"

namespace hazmap::pipeline {

struct DeckPlanOptions {
  planning::DeckSliceOptions slice;
  planning::SkeletonOptions skeleton;
  planning::CompartmentOptions compartments;

  Status Validate() const;  // the slice's and the skeleton's
};

struct DeckPlan {
  planning::DeckGrid grid;
  planning::Skeleton skeleton;
  planning::DeckCompartments compartments;
  uint64_t points_read = 0;
  double read_s = 0, slice_s = 0, skeleton_s = 0, compartments_s = 0;
};

// The map points in the deck's z band; INVALID_ARGUMENT for bad slice options.
Result<PointCloud> ReadDeckPoints(const storage::PointGrid& points,
                                  const planning::DeckSliceOptions& slice);

// `walk` is the session's (refined) trajectory; its poses on this deck seed
// the free space SliceDeck.
Result<DeckPlan> PlanDeck(const storage::PointGrid& points, const std::vector<StampedPose>& walk,
                          const DeckPlanOptions& options, const Interrupter& interrupter);

}  // namespace hazmap::pipeline
