// PNG pictures of a map directory for people: the structure in grey (point
// density of a slab), with a layer over it — the gas concentration heat map
// with a colour bar, the walk and the hotspots' sources (the ship-mapping paper, Fig. 7); or
// the fused label grid's surface nearest the viewer in true colour, by class
// (with a legend) or by label confidence (with a colour bar); or a deck's
// plan: slice, skeleton, compartments, openings and a path.
#pragma once

#include <filesystem>
#include <limits>
#include <string>

#include "pipeline/deck_planning.h"
#include "processing/core/status.h"

namespace hazmap::pipeline {

enum class RenderView {
  kTop,      // looking down: x to the right, y up, over z in [lo, hi]
  kSection,  // looking along +y: x to the right, z up, over y in [lo, hi]
};

struct RenderOptions {
  std::string layer = "gas";  // "gas", "structure", "colour", "labels", "confidence" or "skeleton"
  std::string species;        // gas: a column or its name; empty = the first with a hotspot
  RenderView view = RenderView::kTop;
  // The slab drawn (z for kTop, y for kSection); NaN = the map's extent.
  double slab_lo_m = std::numeric_limits<double>::quiet_NaN();
  double slab_hi_m = std::numeric_limits<double>::quiet_NaN();
  double pixels_per_m = 40;  // reduced when the picture would exceed max_side_px
  int max_side_px = 3000;
  double min_confidence = 0.2;  // gas cells less sure than this are not coloured
  // skeleton: the deck (floor height, world z) and, optionally, a path to draw.
  double floor_z_m = std::numeric_limits<double>::quiet_NaN();
  std::vector<Eigen::Vector2d> path_ends_m;  // empty, or start and goal
  double path_clearance_m = 0.3;
};

struct RenderResult {
  int width_px = 0, height_px = 0;
  double pixels_per_m = 0;
  uint64_t points_drawn = 0;
  std::string species;                // gas layer drawn
  double value_lo = 0, value_hi = 0;  // the colour bar's range
  int hotspots = 0;
  uint64_t voxels_drawn = 0;           // label layers
  int classes = 0;                     // in the legend
  int compartments = 0, openings = 0;  // skeleton layer
  double path_length_m = 0;
};

// Writes `out_png` from map_dir (points.vdb and, for the gas layer, gas.vdb
// and gas.json; for the label layers labels.vdb and labels.json).
Result<RenderResult> RenderMap(const std::filesystem::path& map_dir,
                               const std::filesystem::path& out_png, const RenderOptions& options);

// A deck's plan from above: free space light, structure dark, unknown grey,
// compartments tinted and numbered, the skeleton coloured by clearance, the
// openings in red with their widths, and `path_m` (if any) in blue.
Result<RenderResult> RenderDeck(const DeckPlan& plan, const std::filesystem::path& out_png,
                                const std::vector<Eigen::Vector2d>& path_m,
                                double pixels_per_m = 40);

}  // namespace hazmap::pipeline
