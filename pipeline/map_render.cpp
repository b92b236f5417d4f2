#include "pipeline/map_render.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "ingest/session.h"
#include "pipeline/gas_mapping.h"
#include "pipeline/label_layer.h"
#include "pipeline/process_session.h"
#include "processing/planning/path_planner.h"
#include "storage/point_grid.h"

namespace hazmap::pipeline {
namespace {

constexpr int kTitle_px = 34, kBar_px = 130, kLegend_px = 210, kMargin_px = 12;

// The picture's frame: which world axes are drawn and the pixel of a point.
struct Frame {
  int u_axis = 0, v_axis = 1, slab_axis = 2;
  double u0 = 0, v1 = 0, ppm = 1;  // world u at the left edge, v at the top
  int width = 0, height = 0;       // of the map area
  cv::Point2d Pixel(const Eigen::Vector3d& p) const {
    return {kMargin_px + (p[u_axis] - u0) * ppm, kTitle_px + (v1 - p[v_axis]) * ppm};
  }
};

cv::Vec3b ConfidenceColour(double t) {  // BGR, viridis
  static const cv::Mat lut = [] {
    cv::Mat ramp(1, 256, CV_8UC1), out;
    for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(i) = uint8_t(i);
    cv::applyColorMap(ramp, out, cv::COLORMAP_VIRIDIS);
    return out;
  }();
  return lut.at<cv::Vec3b>(0, std::clamp(int(std::lround(255 * t)), 0, 255));
}

cv::Vec3b HeatColour(double t) {
  static const cv::Mat lut = [] {
    cv::Mat ramp(1, 256, CV_8UC1), out;
    for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(i) = uint8_t(i);
    cv::applyColorMap(ramp, out, cv::COLORMAP_INFERNO);
    return out;
  }();
  // Skip the near-black start: low concentrations stay visible over grey.
  const int i = std::clamp(int(std::lround(60 + 195 * std::clamp(t, 0.0, 1.0))), 0, 255);
  return lut.at<cv::Vec3b>(0, i);
}

void Text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.5,
          cv::Scalar colour = {30, 30, 30}) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

std::string Fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

// A vertical colour bar at `at` for a map area `map_height_px` high: five
// ticks from lo to hi, the unit below.
void ColourBar(cv::Mat& img, cv::Point at, int map_height_px, cv::Vec3b (*colour)(double),
               double lo, double hi, int decimals, const std::string& unit) {
  const int bh = std::max(60, std::min(map_height_px - 20, 300));
  for (int y = 0; y < bh; ++y) {
    const cv::Vec3b c = colour(1.0 - double(y) / (bh - 1));
    cv::line(img, {at.x, at.y + y}, {at.x + 18, at.y + y}, cv::Scalar(c[0], c[1], c[2]));
  }
  cv::rectangle(img, at, {at.x + 18, at.y + bh}, cv::Scalar(60, 60, 60));
  for (int k = 0; k <= 4; ++k) {
    const int y = at.y + int(std::lround((bh - 1) * (1.0 - k / 4.0)));
    cv::line(img, {at.x + 18, y}, {at.x + 23, y}, cv::Scalar(60, 60, 60));
    Text(img, Fixed(lo + (hi - lo) * k / 4.0, decimals), {at.x + 26, y + 4}, 0.4);
  }
  Text(img, unit, {at.x, at.y + bh + 18}, 0.45);
}

}  // namespace

namespace {

// The deck's plan from the map directory's points and refined walk.
Result<RenderResult> RenderSkeleton(const std::filesystem::path& map_dir,
                                    const std::filesystem::path& out_png, const RenderOptions& o) {
  if (!std::isfinite(o.floor_z_m))
    return InvalidArgument("render: the skeleton layer needs the deck's floor height (--floor Z)");
  if (!o.path_ends_m.empty() && o.path_ends_m.size() != 2)
    return InvalidArgument("render: a path needs a start and a goal");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, OpenMapPoints(map_dir));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> walk,
                          ingest::ReadTumTrajectory(map_dir / kRefinedTrajectory));
  DeckPlanOptions po;
  po.slice.floor_z_m = o.floor_z_m;
  HAZMAP_ASSIGN_OR_RETURN(DeckPlan plan, PlanDeck(*grid, walk, po, {}));
  std::vector<Eigen::Vector2d> path;
  double length = 0;
  if (o.path_ends_m.size() == 2) {
    const planning::ClearanceMap clearance = planning::ComputeClearance(plan.grid);
    planning::PathOptions path_options;
    path_options.clearance_m = o.path_clearance_m;
    HAZMAP_ASSIGN_OR_RETURN(planning::PlannedPath p,
                            planning::PlanPath(plan.grid, clearance, plan.skeleton,
                                               o.path_ends_m[0], o.path_ends_m[1], path_options));
    path = p.waypoints_m;
    length = p.length_m;
  }
  Result<RenderResult> r = RenderDeck(plan, out_png, path, o.pixels_per_m);
  if (!r.ok()) return r.status();
  r->compartments = int(plan.compartments.compartments.size());
  r->openings = int(plan.compartments.openings.size());
  r->path_length_m = length;
  return r;
}

// The layers a picture draws over the structure: a gas species, or the label map.
struct Layers {
  std::optional<GasLayer> gas;
  const SpeciesLayer* species = nullptr;  // into gas
  std::optional<fusion::LabelMap> labels;
  std::vector<ingest::SurfaceClass> classes;
};

bool IsLabelLayer(const std::string& layer) {
  return layer == "colour" || layer == "labels" || layer == "confidence";
}

Status CheckRenderOptions(const RenderOptions& o) {
  if (o.layer != "gas" && o.layer != "structure" && !IsLabelLayer(o.layer))
    return InvalidArgument("render: unknown layer '" + o.layer +
                           "' (use gas, structure, colour, labels, confidence or skeleton)");
  if (!(o.pixels_per_m > 0) || o.max_side_px < 100)
    return InvalidArgument("render: pixels_per_m must be > 0 and max_side_px >= 100");
  if (std::isfinite(o.slab_lo_m) && std::isfinite(o.slab_hi_m) && !(o.slab_lo_m < o.slab_hi_m))
    return InvalidArgument("render: the slab's low end must be below its high end");
  return Status::Ok();
}

Result<Layers> LoadLayers(const std::filesystem::path& map_dir, const RenderOptions& o) {
  Layers out;
  if (o.layer == "gas") {
    HAZMAP_ASSIGN_OR_RETURN(out.gas, ReadGasLayer(map_dir));
    if (!out.gas)
      return FailedPrecondition(map_dir.string() +
                                " has no gas layer (gas.json): the session had no gas.csv or was "
                                "processed with --no-gas; try --layer structure");
    if (!o.species.empty()) {
      out.species = out.gas->Find(o.species);
      if (!out.species)
        return NotFound("render: no gas species '" + o.species + "' in " + map_dir.string());
    } else {
      for (const SpeciesLayer& s : out.gas->species)
        if (!out.species || (out.species->hotspots.empty() && !s.hotspots.empty()))
          out.species = &s;
      if (!out.species)
        return FailedPrecondition(map_dir.string() + ": the gas layer maps no species");
    }
  }
  if (IsLabelLayer(o.layer)) {
    HAZMAP_ASSIGN_OR_RETURN(std::optional<LabelManifest> manifest, ReadLabelManifest(map_dir));
    if (!manifest)
      return FailedPrecondition(map_dir.string() +
                                " has no label layer (labels.json): the session had no camera "
                                "images or was processed with --no-fusion; try --layer structure");
    out.classes = manifest->classes;
    HAZMAP_ASSIGN_OR_RETURN(out.labels, ReadLabelGridsOf(map_dir));
  }
  return out;
}

// The slab drawn: all of the map across the view, [lo, hi] along it.
struct Slab {
  Eigen::Vector3d lo, hi;
  Region region;
};

Slab SlabOf(const RenderOptions& o, const Frame& f) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(-1e7), hi = Eigen::Vector3d::Constant(1e7);
  if (std::isfinite(o.slab_lo_m)) lo[f.slab_axis] = o.slab_lo_m;
  if (std::isfinite(o.slab_hi_m)) hi[f.slab_axis] = o.slab_hi_m;
  return {lo, hi, *Region::FromAxisAligned({lo, hi})};
}

// The frame's extent and scale: the slab's points, and the walk's readings
// for the gas layer, with a margin. Returns the extent's size, m.
Result<Eigen::Vector2d> FitFrame(const storage::PointGrid& grid, const Layers& layers,
                                 const Slab& slab, const RenderOptions& o, Frame& f) {
  Eigen::Vector2d ext_lo = Eigen::Vector2d::Constant(1e300), ext_hi = -ext_lo;
  auto grow = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector2d q(p[f.u_axis], p[f.v_axis]);
    ext_lo = ext_lo.cwiseMin(q);
    ext_hi = ext_hi.cwiseMax(q);
  };
  grid.VisitRegion(slab.region, 1 << 16, UINT64_MAX, [&](const PointCloud& c) {
    for (const Eigen::Vector3f& p : c.xyz_m) grow(p.cast<double>());
    return true;
  });
  if (layers.gas)
    for (const Eigen::Vector3d& p : layers.gas->inlet_world_m)
      if (p[f.slab_axis] >= slab.lo[f.slab_axis] && p[f.slab_axis] <= slab.hi[f.slab_axis]) grow(p);
  if (!(ext_lo.x() <= ext_hi.x()))
    return FailedPrecondition("render: nothing to draw in the slab " +
                              Fixed(slab.lo[f.slab_axis], 2) + " .. " +
                              Fixed(slab.hi[f.slab_axis], 2) + " m; widen it");
  ext_lo.array() -= 0.25;
  ext_hi.array() += 0.25;
  const Eigen::Vector2d size = ext_hi - ext_lo;
  f.ppm = std::min(o.pixels_per_m, double(o.max_side_px) / std::max(size.x(), size.y()));
  f.u0 = ext_lo.x();
  f.v1 = ext_hi.y();
  f.width = std::max(1, int(std::ceil(size.x() * f.ppm)));
  f.height = std::max(1, int(std::ceil(size.y() * f.ppm)));
  return size;
}

// The structure: the slab's point density per pixel, log-scaled to grey.
void DrawStructure(const storage::PointGrid& grid, const Slab& slab, const Frame& f,
                   cv::Mat& map_area, RenderResult& r) {
  cv::Mat count(f.height, f.width, CV_32FC1, cv::Scalar(0));
  grid.VisitRegion(slab.region, 1 << 16, UINT64_MAX, [&](const PointCloud& c) {
    for (const Eigen::Vector3f& p : c.xyz_m) {
      const cv::Point2d px = f.Pixel(p.cast<double>()) - cv::Point2d(kMargin_px, kTitle_px);
      const int x = int(px.x), y = int(px.y);
      if (x >= 0 && y >= 0 && x < f.width && y < f.height) count.at<float>(y, x) += 1.f;
    }
    r.points_drawn += c.size();
    return true;
  });
  std::vector<float> nonzero;
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x)
      if (float v = count.at<float>(y, x); v > 0) nonzero.push_back(v);
  float top = 1;
  if (!nonzero.empty()) {
    const size_t k = size_t(0.98 * double(nonzero.size() - 1));
    std::nth_element(nonzero.begin(), nonzero.begin() + long(k), nonzero.end());
    top = std::max(1.f, nonzero[k]);
  }
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const float v = count.at<float>(y, x);
      if (v <= 0) continue;
      const double t = std::min(1.0, double(std::log1p(v) / std::log1p(top)));
      const uint8_t g = uint8_t(215 - 165 * t);
      map_area.at<cv::Vec3b>(y, x) = {g, g, g};
    }
}

// "top view, z 1.00 .. 2.00 m".
std::string ViewTitle(const RenderOptions& o) {
  std::string title = o.view == RenderView::kTop ? "top view" : "section";
  const char* slab_name = o.view == RenderView::kTop ? "z" : "y";
  if (std::isfinite(o.slab_lo_m) || std::isfinite(o.slab_hi_m))
    title += std::string(", ") + slab_name + " " +
             (std::isfinite(o.slab_lo_m) ? Fixed(o.slab_lo_m, 2) : "-") + " .. " +
             (std::isfinite(o.slab_hi_m) ? Fixed(o.slab_hi_m, 2) : "+") + " m";
  return title;
}

// The species' highest confident mean per pixel as heat over the structure,
// the walk, the hotspots' sources with their uncertainty, and the colour bar.
void DrawGas(const GasLayer& gas, const SpeciesLayer& species, const Slab& slab, const Frame& f,
             const RenderOptions& o, cv::Mat& img, cv::Mat& map_area, RenderResult& r) {
  const gas::GasMap& m = species.map;
  r.species = species.name;
  // Highest mean per pixel over the slab's confident cells.
  cv::Mat value(f.height, f.width, CV_32FC1, cv::Scalar(-1e30f));
  cv::Mat conf(f.height, f.width, CV_32FC1, cv::Scalar(0));
  float peak = float(m.background);
  for (size_t i = 0; i < m.size(); ++i) {
    if (m.confidence[i] < o.min_confidence) continue;
    const Eigen::Vector3d c = m.Center(i);
    if (c[f.slab_axis] < slab.lo[f.slab_axis] || c[f.slab_axis] > slab.hi[f.slab_axis]) continue;
    peak = std::max(peak, m.mean[i]);
    const Eigen::Vector3d half = Eigen::Vector3d::Constant(0.5 * m.cell_m);
    const cv::Point2d a = f.Pixel(c - half) - cv::Point2d(kMargin_px, kTitle_px),
                      b = f.Pixel(c + half) - cv::Point2d(kMargin_px, kTitle_px);
    const int x0 = std::max(0, int(std::min(a.x, b.x))),
              x1 = std::min(f.width, int(std::max(a.x, b.x)) + 1);
    const int y0 = std::max(0, int(std::min(a.y, b.y))),
              y1 = std::min(f.height, int(std::max(a.y, b.y)) + 1);
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x)
        if (m.mean[i] > value.at<float>(y, x)) {
          value.at<float>(y, x) = m.mean[i];
          conf.at<float>(y, x) = m.confidence[i];
        }
  }
  r.value_lo = m.background;
  r.value_hi = std::max(double(peak), m.background + 1e-6);
  const double span = r.value_hi - r.value_lo;
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const double t = (value.at<float>(y, x) - r.value_lo) / span;
      if (t <= 0.02) continue;
      const double alpha = std::min(1.0, 0.35 + 0.65 * std::sqrt(t)) * conf.at<float>(y, x);
      cv::Vec3b& px = map_area.at<cv::Vec3b>(y, x);
      const cv::Vec3b heat = HeatColour(t);
      for (int k = 0; k < 3; ++k) px[k] = uint8_t((1 - alpha) * px[k] + alpha * heat[k]);
    }
  // The walk, then the hotspots' sources with their uncertainty.
  std::vector<cv::Point> walk;
  for (const Eigen::Vector3d& p : gas.inlet_world_m) {
    const cv::Point2d px = f.Pixel(p);
    walk.emplace_back(int(px.x), int(px.y));
  }
  if (walk.size() > 1) cv::polylines(img, walk, false, cv::Scalar(200, 120, 40), 1, cv::LINE_AA);
  for (const gas::GasHotspot& h : species.hotspots) {
    if (h.source_m[f.slab_axis] < slab.lo[f.slab_axis] - 1 ||
        h.source_m[f.slab_axis] > slab.hi[f.slab_axis] + 1)
      continue;
    const cv::Point2d px = f.Pixel(h.source_m);
    const cv::Point c(int(px.x), int(px.y));
    cv::circle(img, c, std::max(6, int(h.source_uncertainty_m * f.ppm)), cv::Scalar(255, 60, 0), 2,
               cv::LINE_AA);
    cv::drawMarker(img, c, cv::Scalar(255, 60, 0), cv::MARKER_CROSS, 12, 2);
    Text(img,
         "#" + std::to_string(r.hotspots) + " " + Fixed(h.source_value, 0) + " " + species.unit,
         c + cv::Point(9, -9), 0.45, cv::Scalar(120, 30, 0));
    ++r.hotspots;
  }
  ColourBar(img, {kMargin_px * 2 + f.width + 10, kTitle_px + 10}, f.height, HeatColour, r.value_lo,
            r.value_hi, span < 10 ? 1 : 0, species.unit);
}

// The label voxel nearest the viewer per pixel (highest z from the top,
// lowest y in a section looking along +y) as its colour, class or
// confidence, with a legend or a colour bar. Returns the title's start.
std::string DrawLabels(const fusion::LabelMap& labels,
                       const std::vector<ingest::SurfaceClass>& classes, const Slab& slab,
                       const Frame& f, const RenderOptions& o, cv::Mat& img, cv::Mat& map_area,
                       RenderResult& r) {
  // The voxel nearest the viewer per pixel: highest z from the top, lowest y
  // in a section looking along +y.
  const fusion::LabelMap& m = labels;
  const double sign = o.view == RenderView::kTop ? 1.0 : -1.0;
  cv::Mat depth(f.height, f.width, CV_32FC1, cv::Scalar(-1e30f));
  cv::Mat which(f.height, f.width, CV_32SC1, cv::Scalar(-1));
  const Eigen::Vector3d half = Eigen::Vector3d::Constant(0.5 * m.voxel_m);
  for (size_t i = 0; i < m.voxels.size(); ++i) {
    const Eigen::Vector3d c = m.Center(m.voxels[i]);
    if (c[f.slab_axis] < slab.lo[f.slab_axis] || c[f.slab_axis] > slab.hi[f.slab_axis]) continue;
    const float d = float(sign * c[f.slab_axis]);
    const cv::Point2d a = f.Pixel(c - half) - cv::Point2d(kMargin_px, kTitle_px),
                      b = f.Pixel(c + half) - cv::Point2d(kMargin_px, kTitle_px);
    const int x0 = std::max(0, int(std::min(a.x, b.x))),
              x1 =
                  std::min(f.width, std::max(int(std::max(a.x, b.x)), int(std::min(a.x, b.x)) + 1));
    const int y0 = std::max(0, int(std::min(a.y, b.y))),
              y1 = std::min(f.height,
                            std::max(int(std::max(a.y, b.y)), int(std::min(a.y, b.y)) + 1));
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x)
        if (d > depth.at<float>(y, x)) {
          depth.at<float>(y, x) = d;
          which.at<int32_t>(y, x) = int32_t(i);
        }
  }
  std::map<uint16_t, uint64_t> drawn;  // class: pixels
  auto class_colour = [&](uint16_t label) {
    for (const ingest::SurfaceClass& k : classes)
      if (k.id == label) return cv::Vec3b(k.colour[2], k.colour[1], k.colour[0]);
    // Unknown ids: a stable hue of their own.
    cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar((label * 47) % 180, 200, 220)), bgr;
    cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
    return bgr.at<cv::Vec3b>(0, 0);
  };
  std::vector<bool> counted(m.voxels.size(), false);
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const int32_t i = which.at<int32_t>(y, x);
      if (i < 0) continue;
      const fusion::LabelVoxel& v = m.voxels[size_t(i)];
      if (!counted[size_t(i)]) counted[size_t(i)] = true, ++r.voxels_drawn;
      cv::Vec3b& px = map_area.at<cv::Vec3b>(y, x);
      if (o.layer == "colour") {
        if (v.rgb[0] | v.rgb[1] | v.rgb[2]) px = {v.rgb[2], v.rgb[1], v.rgb[0]};
      } else if (v.label != 0) {
        px = o.layer == "labels" ? class_colour(v.label) : ConfidenceColour(v.confidence);
        ++drawn[v.label];
      }
    }
  const int bx = kMargin_px * 2 + f.width + 10, by = kTitle_px + 10;
  if (o.layer == "labels") {
    // Legend: the classes drawn, most pixels first.
    std::vector<std::pair<uint64_t, uint16_t>> order;
    for (const auto& [label, n] : drawn) order.push_back({n, label});
    std::sort(order.rbegin(), order.rend());
    int y = by;
    for (const auto& [n, label] : order) {
      if (y > kTitle_px + std::max(f.height, 200) - 10) break;
      const cv::Vec3b c = class_colour(label);
      cv::rectangle(img, {bx, y}, {bx + 14, y + 14}, cv::Scalar(c[0], c[1], c[2]), cv::FILLED);
      cv::rectangle(img, {bx, y}, {bx + 14, y + 14}, cv::Scalar(60, 60, 60));
      Text(img, ClassName(classes, label), {bx + 20, y + 12}, 0.42);
      y += 19;
      ++r.classes;
    }
    return "labels (fused, " + Fixed(100 * m.voxel_m, 0) + " cm), ";
  } else if (o.layer == "confidence") {
    ColourBar(img, {bx, by}, f.height, ConfidenceColour, 0.0, 1.0, 2, "label conf.");
    return "label confidence, ";
  } else {
    return "true colour (fused), ";
  }
}

// A scale bar: 1 m (or 5 m on large maps).
void DrawScaleBar(const Frame& f, const Eigen::Vector2d& size_m, cv::Mat& img) {
  const double bar_m = size_m.x() > 40 ? 5.0 : 1.0;
  const int sx = kMargin_px, sy = img.rows - 12;
  cv::line(img, {sx, sy}, {sx + int(bar_m * f.ppm), sy}, cv::Scalar(30, 30, 30), 2);
  Text(img, Fixed(bar_m, 0) + " m", {sx + int(bar_m * f.ppm) + 6, sy + 4}, 0.4);
}

}  // namespace

Result<RenderResult> RenderMap(const std::filesystem::path& map_dir,
                               const std::filesystem::path& out_png, const RenderOptions& o) {
  if (o.layer == "skeleton") return RenderSkeleton(map_dir, out_png, o);
  HAZMAP_RETURN_IF_ERROR(CheckRenderOptions(o));
  // The points first: a directory without a map has no layers either.
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, OpenMapPoints(map_dir));
  HAZMAP_ASSIGN_OR_RETURN(Layers layers, LoadLayers(map_dir, o));
  Frame f;
  if (o.view == RenderView::kSection) f.u_axis = 0, f.v_axis = 2, f.slab_axis = 1;
  const Slab slab = SlabOf(o, f);
  HAZMAP_ASSIGN_OR_RETURN(const Eigen::Vector2d size_m, FitFrame(*grid, layers, slab, o, f));

  RenderResult r;
  r.pixels_per_m = f.ppm;
  const int side_px = layers.gas || o.layer == "confidence" ? kBar_px
                      : o.layer == "labels"                 ? kLegend_px
                                                            : 0;
  cv::Mat img(kTitle_px + f.height + kMargin_px + 26, kMargin_px * 2 + f.width + side_px, CV_8UC3,
              cv::Scalar(250, 250, 250));
  cv::Mat map_area = img(cv::Rect(kMargin_px, kTitle_px, f.width, f.height));
  DrawStructure(*grid, slab, f, map_area, r);
  std::string title = ViewTitle(o);
  if (layers.gas) {
    DrawGas(*layers.gas, *layers.species, slab, f, o, img, map_area, r);
    title = "gas " + layers.species->name + " (Kernel DM+V, lag " + Fixed(layers.gas->t90_s, 0) +
            " s), " + title;
  }
  if (layers.labels)
    title = DrawLabels(*layers.labels, layers.classes, slab, f, o, img, map_area, r) + title;
  Text(img, title, {kMargin_px, 22}, 0.55);
  DrawScaleBar(f, size_m, img);
  r.width_px = img.cols;
  r.height_px = img.rows;
  try {
    if (!cv::imwrite(out_png.string(), img))
      return Internal("render: could not write " + out_png.string());
  } catch (const cv::Exception& e) {
    return InvalidArgument("render: " + out_png.string() + ": " + e.what() + " (use a .png name)");
  }
  return r;
}

Result<RenderResult> RenderDeck(const DeckPlan& plan, const std::filesystem::path& out_png,
                                const std::vector<Eigen::Vector2d>& path_m, double pixels_per_m) {
  const planning::DeckGrid& g = plan.grid;
  const int max_side = 4000;
  const double ppm =
      std::min(pixels_per_m, double(max_side) / (std::max(g.width, g.height) * g.cell_m));
  const int w = int(std::ceil(g.width * g.cell_m * ppm)),
            h = int(std::ceil(g.height * g.cell_m * ppm));
  const int width = w + 2 * kMargin_px + kBar_px, height = h + kTitle_px + 30;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  auto pixel = [&](const Eigen::Vector2d& p) {
    return cv::Point2d(kMargin_px + (p.x() - g.origin_m.x()) * ppm,
                       kTitle_px + (g.origin_m.y() + g.height * g.cell_m - p.y()) * ppm);
  };
  // Compartment tints: well-separated hues.
  auto tint = [](uint32_t id) {
    cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(int(id * 47) % 180, 70, 245)), bgr;
    cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
    return bgr.at<cv::Vec3b>(0, 0);
  };
  for (int y = 0; y < g.height; ++y)
    for (int x = 0; x < g.width; ++x) {
      const uint8_t c = g.at(x, y);
      cv::Vec3b colour = c == planning::DeckGrid::kOccupied ? cv::Vec3b(50, 50, 50)
                         : c == planning::DeckGrid::kFree   ? cv::Vec3b(250, 250, 250)
                                                            : cv::Vec3b(200, 200, 200);
      const uint32_t room =
          plan.compartments.cell_compartment.empty()
              ? 0
              : plan.compartments.cell_compartment[size_t(y) * size_t(g.width) + size_t(x)];
      if (c == planning::DeckGrid::kFree && room != 0) colour = tint(room);
      const cv::Point2d p0 = pixel(g.origin_m + g.cell_m * Eigen::Vector2d(x, y + 1));
      cv::rectangle(img, cv::Point(int(p0.x), int(p0.y)),
                    cv::Point(int(std::ceil(p0.x + g.cell_m * ppm)) - 1,
                              int(std::ceil(p0.y + g.cell_m * ppm)) - 1),
                    cv::Scalar(colour[0], colour[1], colour[2]), cv::FILLED);
    }
  double widest = 0.5;
  for (const planning::SkeletonNode& n : plan.skeleton.nodes)
    widest = std::max(widest, n.clearance_m);
  for (const planning::SkeletonEdge& e : plan.skeleton.edges) {
    const cv::Vec3b c = ConfidenceColour(e.clearance_m / widest);
    cv::line(img, pixel(plan.skeleton.nodes[e.a].xy_m), pixel(plan.skeleton.nodes[e.b].xy_m),
             cv::Scalar(c[0], c[1], c[2]), 2, cv::LINE_AA);
  }
  for (const planning::DeckCompartment& c : plan.compartments.compartments)
    Text(img, std::to_string(c.id), pixel(c.centroid_m), 0.5);
  for (size_t i = 1; i < path_m.size(); ++i)
    cv::line(img, pixel(path_m[i - 1]), pixel(path_m[i]), cv::Scalar(220, 90, 20), 3, cv::LINE_AA);
  for (const planning::DeckOpening& o : plan.compartments.openings) {
    cv::circle(img, pixel(o.xy_m), 7, cv::Scalar(30, 30, 220), 2, cv::LINE_AA);
    Text(img, Fixed(o.width_m, 2) + " m", pixel(o.xy_m) + cv::Point2d(9, -6), 0.4,
         cv::Scalar(30, 30, 200));
  }
  ColourBar(img, {kMargin_px + w + 10, kTitle_px + 10}, h, ConfidenceColour, 0.0, widest, 2,
            "clearance m");
  Text(img,
       "deck at z " + Fixed(g.floor_z_m, 2) + " m, slice " + Fixed(g.slice_min_z_m, 2) + "-" +
           Fixed(g.slice_max_z_m, 2) +
           " m: " + std::to_string(plan.compartments.compartments.size()) + " compartments, " +
           std::to_string(plan.compartments.openings.size()) + " openings",
       {kMargin_px, 22}, 0.55);
  const double bar_m = g.width * g.cell_m > 40 ? 5.0 : 1.0;
  cv::line(img, {kMargin_px, height - 12}, {kMargin_px + int(bar_m * ppm), height - 12},
           cv::Scalar(30, 30, 30), 2);
  Text(img, Fixed(bar_m, 0) + " m", {kMargin_px + int(bar_m * ppm) + 6, height - 8}, 0.4);
  try {
    if (!cv::imwrite(out_png.string(), img))
      return Internal("render: could not write " + out_png.string());
  } catch (const cv::Exception& e) {
    return InvalidArgument("render: " + out_png.string() + ": " + e.what() + " (use a .png name)");
  }
  RenderResult r;
  r.width_px = width;
  r.height_px = height;
  r.pixels_per_m = ppm;
  return r;
}

}  // namespace hazmap::pipeline
