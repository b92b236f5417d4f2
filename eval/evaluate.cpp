#include "eval/evaluate.h"

#include <tbb/parallel_for.h>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <sstream>

#include "eval/metrics.h"
#include "ingest/session.h"
#include "pipeline/process_session.h"
#include "sim/truth.h"
#include "storage/point_grid.h"

namespace hazmap::eval {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

Result<std::string> ReadText(const fs::path& p) {
  std::ifstream in(p);
  if (!in) return NotFound(p.string() + ": missing");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Collects metrics and the reasons for the ones that cannot be computed.
class Report {
 public:
  void Set(const std::string& group, const std::string& key, json value) {
    (group.empty() ? j_[key] : j_[group][key]) = std::move(value);
  }
  void Unavailable(const std::string& group, const std::string& key, const std::string& why) {
    Set(group, key, nullptr);
    j_["unavailable"][group.empty() ? key : group + "." + key] = why;
  }
  json Take() { return std::move(j_); }

 private:
  json j_ = json::object();
};

// The IoU of each class the truth holds, by the class's name.
json IouByClassName(const LabelConfusion& confusion) {
  json out = json::object();
  for (const auto& [c, iou] : confusion.PerClassIou())
    if (confusion.InTruth(c) && c > 0 && c < sim::kClassCount)
      out[sim::Classes()[c - 1].name] = iou;
  return out;
}

// The fused labels and colours against the class and the albedo of the true
// surface each point shows ShownPrimitive. Scored on the points an image saw
// (a colour other than black; without colours, a label other than 0), of the
// surface metrics' even subsample.
void FusedLayerMetrics(Report& r, const sim::Scene& scene, const MapProducts& map,
                       const EvalOptions& o) {
  const size_t n = map.points_m.size();
  const bool labels = n > 0 && map.label.size() == n, colours = n > 0 && map.rgb.size() == n;
  if (!labels) r.Unavailable("labels", "miou_fused", "the map has no fused label layer");
  if (!colours) r.Unavailable("colour", "mean_abs_error_8bit", "the map has no colour layer");
  if (!labels && !colours) return;
  const bool normals = map.normal.size() == n;
  const uint64_t stride =
      std::max<uint64_t>(1, (n + o.max_scored_points - 1) / o.max_scored_points);
  const size_t m = (n + stride - 1) / stride;
  auto seen = [&](size_t i) {
    return colours ? map.rgb[i] != std::array<uint8_t, 3>{0, 0, 0} : map.label[i] != 0;
  };
  std::vector<std::optional<uint32_t>> shown(m);
  tbb::parallel_for(size_t(0), m, [&](size_t j) {
    const size_t i = j * stride;
    if (seen(i))
      shown[j] = ShownPrimitive(scene, map.points_m[i].cast<double>(),
                                normals ? map.normal[i] : Eigen::Vector3f::Zero(),
                                o.fused_surface_tolerance_m);
  });
  LabelConfusion confusion;
  std::vector<Eigen::Vector3f> truth_rgb, map_rgb;
  uint64_t scored = 0;
  for (size_t j = 0; j < m; ++j) {
    if (!shown[j]) continue;
    const size_t i = j * stride;
    ++scored;
    if (labels) confusion.Add(scene.primitives[*shown[j]].class_id, map.label[i]);
    if (colours) {
      truth_rgb.push_back(SrgbOfAlbedo(scene.ColorAt(*shown[j], map.points_m[i].cast<double>())));
      map_rgb.emplace_back(map.rgb[i][0], map.rgb[i][1], map.rgb[i][2]);
    }
  }
  const std::string none = "no point an image saw lies within " +
                           std::to_string(o.fused_surface_tolerance_m) + " m of a true surface";
  if (labels) {
    if (const std::optional<double> miou = confusion.MeanIou()) {
      r.Set("labels", "miou_fused", *miou);
      r.Set("labels", "iou_fused_per_class", IouByClassName(confusion));
    } else {
      r.Unavailable("labels", "miou_fused", none);
    }
    r.Set("labels", "fused_points_scored", scored);
  }
  if (colours) {
    if (scored > 0)
      r.Set("colour", "mean_abs_error_8bit", MeanAbsColorError(truth_rgb, map_rgb));
    else
      r.Unavailable("colour", "mean_abs_error_8bit", none);
    r.Set("colour", "points_scored", scored);
  }
}

void SurfaceMetrics(Report& r, const std::string& group, const sim::Scene& scene,
                    const std::vector<Eigen::Vector3f>& points, const EvalOptions& o) {
  const SurfaceError e = SurfaceErrorOf(scene, points, o.surface_cap_m, o.max_scored_points);
  r.Set(group, "surface_rms_m", e.rms_m);
  r.Set(group, "surface_p95_m", e.p95_m);
  r.Set(group, "surface_mean_m", e.mean_m);
  r.Set(group, "points", points.size());
  r.Set(group, "points_scored", e.points);
  r.Set(group, "spacing_median_m", MedianNearestNeighbour(points));
}

bool SameSpecies(const std::string& truth, const std::string& column) {
  return column == truth || column.rfind(truth + "_", 0) == 0;
}

}  // namespace

GasScore ScoreGas(const sim::Scene& scene, const sim::GasField& field,
                  const std::vector<GasDetection>& detections, double false_radius_m) {
  GasScore s;
  s.detections = int(detections.size());
  for (const sim::GasSource& src : field.sources) {
    double best = std::numeric_limits<double>::infinity();
    bool right = false;
    for (const GasDetection& d : detections) {
      if (!SameSpecies(src.species, d.species)) continue;
      const double e = (d.position_m - src.position_m).norm();
      if (e < best) best = e, right = scene.CompartmentAt(d.position_m) == src.compartment;
    }
    s.source_error_m.push_back(best);
    s.right_compartment.push_back(right);
  }
  for (const GasDetection& d : detections) {
    const int here = scene.CompartmentAt(d.position_m);
    bool explained = false;
    for (const sim::GasSource& src : field.sources)
      if (SameSpecies(src.species, d.species) &&
          (here == src.compartment || (d.position_m - src.position_m).norm() <= false_radius_m))
        explained = true;
    if (!explained) ++s.false_detections;
  }
  return s;
}

Result<MapProducts> LoadMapDir(const fs::path& map_dir) {
  MapProducts m;
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid,
                          pipeline::OpenMapPoints(map_dir));
  PointCloud cloud = grid->ReadAll();
  m.points_m = std::move(cloud.xyz_m);
  m.normal = std::move(cloud.normal);
  m.rgb = std::move(cloud.rgb);
  m.label = std::move(cloud.label);
  if (Result<std::string> manifest = ReadText(map_dir / "map.json"); manifest.ok()) {
    try {
      const json j = json::parse(*manifest);
      for (const json& s : j.at("stages")) m.stages.push_back(s.get<std::string>());
    } catch (const json::exception& e) {
      return InvalidArgument((map_dir / "map.json").string() + ": " + e.what());
    }
  }
  if (Result<std::string> gas = ReadText(map_dir / "gas.json"); gas.ok()) {
    try {
      const json j = json::parse(*gas);
      std::vector<GasDetection> found;
      for (const json& sp : j.at("species"))
        for (const json& h : sp.at("hotspots")) {
          const json& p = h.at("source_m");
          found.push_back({sp.at("name").get<std::string>(),
                           {p.at(0).get<double>(), p.at(1).get<double>(), p.at(2).get<double>()}});
        }
      m.gas_hotspots = std::move(found);
    } catch (const json::exception& e) {
      return InvalidArgument((map_dir / "gas.json").string() + ": " + e.what());
    }
  }
  m.denoised = std::find(m.stages.begin(), m.stages.end(), "denoise") != m.stages.end();
  if (fs::exists(map_dir / "points_raw.vdb")) {
    Result<std::shared_ptr<const storage::PointGrid>> raw =
        storage::PointGrid::Open(map_dir / "points_raw.vdb");
    if (!raw.ok()) return raw.status();
    m.raw_points_m = (*raw)->ReadAll().xyz_m;
  }
  if (Result<std::string> t = ReadText(map_dir / "trajectory_refined.txt"); t.ok()) {
    Result<std::vector<StampedPose>> traj =
        ingest::ParseTumTrajectory(*t, "trajectory_refined.txt");
    if (!traj.ok()) return traj.status();
    m.refined_trajectory = std::move(traj).value();
  }
  return m;
}

Result<json> Evaluate(const fs::path& session_dir, const MapProducts& map, const EvalOptions& o) {
  HAZMAP_ASSIGN_OR_RETURN(sim::Truth truth, sim::LoadTruth(session_dir));
  const sim::Scene& scene = truth.scene;
  Report r;
  r.Set("truth", "preset", truth.preset);
  r.Set("truth", "seed", truth.seed);
  r.Set("truth", "frames", truth.trajectory.size());

  // Geometry.
  if (map.points_m.empty()) {
    r.Unavailable("raw", "surface_rms_m", "the map has no points");
  } else if (map.denoised) {
    SurfaceMetrics(r, "denoised", scene, map.points_m, o);
    if (!map.raw_points_m.empty())
      SurfaceMetrics(r, "raw", scene, map.raw_points_m, o);
    else
      r.Unavailable("raw", "surface_rms_m", "the map does not keep its points before denoising");
  } else {
    SurfaceMetrics(r, "raw", scene, map.points_m, o);
    r.Unavailable("denoised", "surface_rms_m",
                  "the map was not denoised (stages: " +
                      (map.stages.empty() ? std::string("unknown") : json(map.stages).dump()) +
                      ")");
  }
  r.Set("", "completeness",
        Completeness(truth.observed_surface_m, map.points_m, o.completeness_radius_m));
  r.Set("", "completeness_radius_m", o.completeness_radius_m);
  if (map.denoised && !map.raw_points_m.empty())
    r.Set("raw", "completeness",
          Completeness(truth.observed_surface_m, map.raw_points_m, o.completeness_radius_m));

  // Trajectories.
  HAZMAP_ASSIGN_OR_RETURN(std::string traj_text, ReadText(session_dir / "trajectory.txt"));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> input,
                          ingest::ParseTumTrajectory(traj_text, "trajectory.txt"));
  HAZMAP_ASSIGN_OR_RETURN(TrajectoryError ate_in, AbsoluteTrajectoryError(truth.trajectory, input));
  r.Set("trajectory", "ate_input_m", ate_in.rmse_m);
  r.Set("trajectory", "ate_input_max_m", ate_in.max_m);
  if (map.refined_trajectory) {
    Result<TrajectoryError> ate =
        AbsoluteTrajectoryError(truth.trajectory, *map.refined_trajectory);
    if (!ate.ok()) return ate.status();
    r.Set("trajectory", "ate_refined_m", ate->rmse_m);
    r.Set("trajectory", "ate_refined_max_m", ate->max_m);
  } else {
    r.Unavailable("trajectory", "ate_refined_m", "the map has no refined trajectory");
  }

  // Label masks of the session against the true class images.
  if (truth.label_images.empty()) {
    r.Unavailable("labels", "miou_masks", "the session has no camera or label masks");
  } else {
    LabelConfusion confusion;
    for (const std::string& name : truth.label_images) {
      const cv::Mat t =
          cv::imread((session_dir / "truth/labels" / name).string(), cv::IMREAD_UNCHANGED);
      const cv::Mat p = cv::imread((session_dir / "labels" / name).string(), cv::IMREAD_UNCHANGED);
      if (t.empty() || p.empty() || t.size != p.size || t.type() != CV_16UC1 ||
          p.type() != CV_16UC1)
        return InvalidArgument("labels/" + name +
                               ": missing, unreadable or not 16-bit like its truth");
      for (int v = 0; v < t.rows; ++v)
        for (int u = 0; u < t.cols; ++u) confusion.Add(t.at<uint16_t>(v, u), p.at<uint16_t>(v, u));
    }
    r.Set("labels", "miou_masks", *confusion.MeanIou());
    r.Set("labels", "iou_masks_per_class", IouByClassName(confusion));
  }
  FusedLayerMetrics(r, scene, map, o);
  r.Unavailable("visibility", "precision",
                "a query's answer, not a map layer: hazmap-bench visibility scores it");
  r.Unavailable("visibility", "recall",
                "a query's answer, not a map layer: hazmap-bench visibility scores it");
  if (truth.has_gas) {
    r.Set("gas", "sources", truth.gas.sources.size());
    if (map.gas_hotspots) {
      const GasScore g = ScoreGas(truth.scene, truth.gas, *map.gas_hotspots);
      std::vector<double> errors = g.source_error_m;
      std::sort(errors.begin(), errors.end());
      const double median = errors.empty() ? 0.0 : errors[errors.size() / 2];
      r.Set("gas", "hotspots", g.detections);
      if (std::isfinite(median))
        r.Set("gas", "source_error_m", median);
      else
        r.Unavailable("gas", "source_error_m", "no hotspot of a source's species");
      json listed = json::array();  // null: no hotspot of that source's species
      for (double e : errors) listed.push_back(std::isfinite(e) ? json(e) : json(nullptr));
      r.Set("gas", "source_errors_m", listed);
      r.Set("gas", "right_compartment",
            double(std::count(g.right_compartment.begin(), g.right_compartment.end(), true)) /
                double(std::max<size_t>(1, g.right_compartment.size())));
      r.Set("gas", "false_hotspots", g.false_detections);
    } else {
      r.Unavailable("gas", "source_error_m", "the map has no gas layer");
      r.Unavailable("gas", "right_compartment", "the map has no gas layer");
      r.Unavailable("gas", "false_hotspots", "the map has no gas layer");
    }
  } else {
    r.Unavailable("gas", "source_error_m", "the simulation has no gas sources");
  }
  return r.Take();
}

}  // namespace hazmap::eval
