#include "pipeline/process_session.h"

#include <tbb/task_group.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>

#include "ingest/imu.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "pipeline/label_layer.h"
#include "processing/huge_pages.h"
#include "storage/files.h"

namespace hazmap::pipeline {
namespace {

using nlohmann::json;

// Job fractions at which each stage ends.
constexpr double kAccumulateEnd = 0.6, kRawWriteEnd = 0.65, kDenoiseEnd = 0.82, kOutliersEnd = 0.89,
                 kNormalsEnd = 0.91, kFusionEnd = 0.945, kLabelsEnd = 0.95, kEvidenceEnd = 0.955,
                 kGasEnd = 0.96;

struct Keys {
  std::vector<std::pair<const char*, double*>> numbers;
  std::vector<std::pair<const char*, bool*>> flags;
  std::vector<std::pair<const char*, int*>> integers;
};

Keys KeysOf(ProcessOptions& o) {
  return {{{"voxel_size_m", &o.accumulate.voxel_size_m},
           {"min_range_m", &o.accumulate.min_range_m},
           {"max_range_m", &o.accumulate.max_range_m},
           {"grid_voxel_size_m", &o.grid.grid_voxel_size_m},
           {"denoise_outer_voxel_m", &o.denoise_options.outer_voxel_m},
           {"denoise_inner_voxel_m", &o.denoise_options.inner_voxel_m},
           {"denoise_sigma_cells", &o.denoise_options.gaussian_sigma_cells},
           {"denoise_target_density_pts_cm3", &o.denoise_options.target_density_pts_cm3},
           {"denoise_max_shift_m", &o.denoise_options.max_shift_m},
           {"denoise_ridge_ratio", &o.denoise_options.ridge_ratio},
           {"outlier_std_ratio", &o.outliers.std_ratio},
           {"outlier_search_radius_m", &o.outliers.search_radius_m},
           {"refine_map_voxel_m", &o.refine_options.map_voxel_m},
           {"refine_map_cell_m", &o.refine_options.map_cell_m},
           {"refine_source_voxel_m", &o.refine_options.source_voxel_m},
           {"refine_max_correction_m", &o.refine_options.max_correction_m},
           {"refine_max_correction_deg", &o.refine_options.max_correction_deg},
           {"refine_min_inlier_share", &o.refine_options.min_inlier_share},
           {"fusion_distance_share", &o.fusion_options.fusion.distance_share},
           {"label_voxel_m", &o.labels.voxel_m},
           {"gas_cell_m", &o.gas_options.map.cell_m},
           {"gas_kernel_sigma_m", &o.gas_options.map.kernel_sigma_m},
           {"gas_relative_threshold", &o.gas_options.hotspots.relative_threshold},
           {"gas_min_volume_m3", &o.gas_options.hotspots.min_volume_m3}},
          {{"deskew", &o.deskew},
           {"denoise_across_surface_only", &o.denoise_options.across_surface_only},
           {"refine", &o.refine},
           {"denoise", &o.denoise},
           {"outliers", &o.remove_outliers},
           {"normals", &o.normals},
           {"fusion", &o.fusion},
           {"evidence", &o.evidence},
           {"gas", &o.gas},
           {"gas_compensate_lag", &o.gas_options.compensate_lag},
           {"keep_raw", &o.keep_raw}},
          {{"denoise_window", &o.denoise_options.gaussian_window},
           {"denoise_iterations", &o.denoise_options.max_iterations},
           {"outlier_k", &o.outliers.k},
           {"outlier_statistics_step", &o.outliers.statistics_step},
           {"normal_k", &o.normal_options.k},
           {"refine_iterations", &o.refine_options.max_iterations},
           {"refine_map_window_frames", &o.refine_options.map_window_frames},
           {"refine_map_faces", &o.refine_options.map_faces}}};
}

Eigen::Vector3d Lo(const PointCloud& c) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300);
  for (const Eigen::Vector3f& p : c.xyz_m) lo = lo.cwiseMin(p.cast<double>());
  return lo;
}
Eigen::Vector3d Hi(const PointCloud& c) {
  Eigen::Vector3d hi = Eigen::Vector3d::Constant(-1e300);
  for (const Eigen::Vector3f& p : c.xyz_m) hi = hi.cwiseMax(p.cast<double>());
  return hi;
}

}  // namespace

std::string ProcessOptionsToJson(const ProcessOptions& options) {
  ProcessOptions o = options;
  json j = json::object();
  const Keys k = KeysOf(o);
  for (const auto& [name, v] : k.numbers) j[name] = *v;
  for (const auto& [name, v] : k.flags) j[name] = *v;
  for (const auto& [name, v] : k.integers) j[name] = *v;
  return j.dump();
}

Result<ProcessOptions> ProcessOptionsFromJson(const std::string& text, const ProcessOptions& base) {
  ProcessOptions o = base;
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
    return InvalidArgument(std::string("processing options: ") + e.what());
  }
  if (!j.is_object()) return InvalidArgument("processing options must be a JSON object");
  const Keys keys = KeysOf(o);
  for (const auto& [key, value] : j.items()) {
    bool known = false;
    for (const auto& [name, v] : keys.numbers)
      if (key == name) {
        if (!value.is_number())
          return InvalidArgument("processing options: '" + key + "' must be a number");
        *v = value.get<double>();
        known = true;
      }
    for (const auto& [name, v] : keys.flags)
      if (key == name) {
        if (!value.is_boolean())
          return InvalidArgument("processing options: '" + key + "' must be true or false");
        *v = value.get<bool>();
        known = true;
      }
    for (const auto& [name, v] : keys.integers)
      if (key == name) {
        if (!value.is_number_integer())
          return InvalidArgument("processing options: '" + key + "' must be an integer");
        *v = value.get<int>();
        known = true;
      }
    if (!known) return InvalidArgument("processing options: unknown key '" + key + "'");
  }
  HAZMAP_RETURN_IF_ERROR(VoxelAccumulator::Validate(o.accumulate));
  if (!(o.grid.grid_voxel_size_m > 0)) return InvalidArgument("grid_voxel_size_m must be > 0");
  if (!(o.labels.voxel_m >= 0.005 && o.labels.voxel_m <= 1.0))
    return InvalidArgument("label_voxel_m must be in 0.005 .. 1 m");
  if (!(o.gas_options.map.cell_m > 0) || !(o.gas_options.map.kernel_sigma_m > 0))
    return InvalidArgument("gas_cell_m and gas_kernel_sigma_m must be > 0");
  const RefineOptions& r = o.refine_options;
  if (!(r.map_voxel_m > 0) || !(r.source_voxel_m > 0))
    return InvalidArgument("refine_map_voxel_m and refine_source_voxel_m must be > 0");
  if (!(r.map_cell_m >= 0 && r.map_cell_m < r.map_voxel_m))
    return InvalidArgument(
        "refine_map_cell_m must be at least 0 (0: every point) and below refine_map_voxel_m");
  if (r.map_faces < 1 || r.map_faces > RefineOptions::kMaxMapFaces)
    return InvalidArgument("refine_map_faces must be in 1 .. " +
                           std::to_string(RefineOptions::kMaxMapFaces));
  return o;
}

Result<storage::MapRecord> ProcessSession(const std::filesystem::path& raw_dir,
                                          const std::vector<storage::FrameRecord>& frames,
                                          const std::filesystem::path& map_dir,
                                          const ProcessOptions& options,
                                          const JobProgress& progress) {
  HAZMAP_RETURN_IF_ERROR(VoxelAccumulator::Validate(options.accumulate));
  auto report = [&](std::string_view stage, double f, std::string_view msg) {
    if (progress.report) progress.report(stage, f, msg);
  };
  auto cancelled = [&] { return progress.is_cancelled && progress.is_cancelled(); };
  // A stage's own progress mapped into the job's [from, to].
  auto within = [&](const char* stage, double from, double to) {
    Interrupter i;
    i.is_cancelled = cancelled;
    i.on_progress = [=, &report](double f, std::string_view msg) {
      report(stage, from + (to - from) * f, msg);
    };
    return i;
  };
  if (frames.empty()) return InvalidArgument("session has no frames");

  std::vector<StampedPose> poses;
  for (const storage::FrameRecord& f : frames) poses.push_back(f.pose);
  const TrajectoryInterpolator trajectory(poses);
  // With an IMU, each frame moves as the IMU says (processing/deskew.h).
  Result<std::optional<std::vector<ImuMotionSample>>> imu = ingest::ReadImuInLidarAxes(raw_dir);
  if (!imu.ok()) return imu.status();
  std::vector<std::string> stages;
  if (options.deskew) stages.push_back("deskew");
  if (options.refine) stages.push_back("refine");
  stages.push_back("accumulate");
  LocalMapRefiner refiner(options.refine_options);
  // The last accepted fit's correction carries over to the next frame's guess.
  Eigen::Isometry3d correction = Eigen::Isometry3d::Identity();
  std::vector<StampedPose> refined;
  uint64_t rejected = 0;
  int rejected_in_a_row = 0;
  constexpr int kRejectedBeforeMapFollowsInput = 10;  // 1 s at 10 Hz

  VoxelAccumulator acc(options.accumulate);
  // Each frame merges into the accumulator on another thread while the next
  // one is read and refined: one merge at a time and in frame order, so the
  // cloud is the one a sequential run gives. Returns wait for the merge.
  tbb::task_group merging;
  Status merged = Status::Ok();
  struct WaitOnReturn {
    tbb::task_group& group;
    ~WaitOnReturn() {
      try {
        group.wait();
      } catch (...) {  // the function is already returning an error
      }
    }
  } wait_on_return{merging};
  uint64_t points_read = 0;
  auto last_report = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  // Wall time of each stage, s, for map.json: frames (read, deskew, refine,
  // accumulate) and then the whole-cloud stages.
  json seconds = json::object();
  auto stage_start = std::chrono::steady_clock::now();
  auto lap = [&](const char* stage) {
    const auto now = std::chrono::steady_clock::now();
    seconds[stage] = std::chrono::duration<double>(now - stage_start).count();
    stage_start = now;
  };
  for (size_t i = 0; i < frames.size(); ++i) {
    if (cancelled()) return Cancelled("processing cancelled at frame " + std::to_string(i));
    Result<PointCloud> cloud = ingest::ReadPcd(raw_dir / frames[i].path, frames[i].path);
    if (!cloud.ok()) return cloud.status();
    points_read += cloud->size();
    Eigen::Isometry3d pose = frames[i].pose.T_world_lidar;
    if (options.refine && cloud->size() > 0) {
      const PointCloud original = *cloud;
      // The input trajectory's motion since the last accepted fit.
      const Eigen::Isometry3d predicted = correction * pose;
      Eigen::Isometry3d guess = predicted;
      const double stamp_s = frames[i].pose.stamp_s;
      // The frame's motion for deskewing (the input trajectory's frame-to-frame
      // jitter would bend the frame). Without an IMU: constant velocity from
      // the previous refined pose to this frame's guess, then to its fit in a
      // second pass. With one: as the IMU says, at the velocity that
      // carries the sensor over the refined poses of the last 0.4 s; the fit
      // does not change that, so one pass.
      std::optional<TrajectoryInterpolator> motion;
      if (options.deskew && *imu && !refined.empty()) {
        const StampedPose& a = refined[refined.size() - std::min<size_t>(refined.size(), 5)];
        const StampedPose b = &a != &refined.back() ? refined.back() : StampedPose{stamp_s, guess};
        const float duration_s = original.has_time()
                                     ? *std::max_element(original.t_s.begin(), original.t_s.end())
                                     : 0.0f;
        motion = ImuFrameMotion(**imu, a, b, stamp_s, double(duration_s) + 1e-3);
      }
      auto deskew = [&] {
        *cloud = original;
        if (motion)
          DeskewFrame(*cloud, stamp_s, *motion, options.deskew_options);
        else if (refined.empty())
          DeskewFrame(*cloud, stamp_s, trajectory, options.deskew_options);
        else
          DeskewFrame(*cloud, stamp_s, TrajectoryInterpolator({refined.back(), {stamp_s, guess}}),
                      options.deskew_options);
      };
      RefineResult fit;
      for (int pass = 0; pass < (options.deskew && !motion ? 2 : 1); ++pass) {
        if (options.deskew) deskew();
        fit = refiner.Refine(*cloud, guess);
        if (!fit.accepted) break;
        guess = fit.T_world_lidar;
      }
      if (fit.accepted) {
        pose = fit.T_world_lidar;
        correction = pose * frames[i].pose.T_world_lidar.inverse();
      } else {
        // Keep the input's pose as the last accepted correction carries it,
        // not the fit. Not the raw input pose either: on the `ship` walk the
        // 207 rejected frames sat 2.7 m (RMS) from the truth that way, nearly
        // half of the walk's squared trajectory error (BENCHMARKS).
        ++rejected;
        pose = predicted;
        if (options.deskew) {
          *cloud = original;
          DeskewFrame(*cloud, frames[i].pose.stamp_s, trajectory, options.deskew_options);
        }
      }
      // A rejected frame stays out of the registration map (a misplaced one
      // would misplace part of the window, and the fits after it), unless
      // fits keep failing: then the map follows the input's motion again.
      rejected_in_a_row = fit.accepted ? 0 : rejected_in_a_row + 1;
      if (fit.accepted || rejected_in_a_row >= kRejectedBeforeMapFollowsInput)
        refiner.Insert(*cloud, pose);
    } else if (options.deskew) {
      DeskewFrame(*cloud, frames[i].pose.stamp_s, trajectory, options.deskew_options);
    }
    refined.push_back({frames[i].pose.stamp_s, pose});
    merging.wait();
    HAZMAP_RETURN_IF_ERROR(merged);
    const size_t voxels = acc.voxel_count();  // read while no merge runs
    merging.run(
        [&acc, &merged, frame = std::move(*cloud), pose] { merged = acc.Add(frame, pose); });
    const auto now = std::chrono::steady_clock::now();
    if (now - last_report > std::chrono::milliseconds(200) || i + 1 == frames.size()) {
      last_report = now;
      report("accumulate", kAccumulateEnd * double(i + 1) / double(frames.size()),
             "frame " + std::to_string(i + 1) + "/" + std::to_string(frames.size()) + ", " +
                 std::to_string(voxels) + " voxels");
    }
  }
  merging.wait();
  HAZMAP_RETURN_IF_ERROR(merged);
  if (cancelled()) return Cancelled("processing cancelled before writing the map");
  PointCloud world = acc.Extract();
  lap("frames");
  // Free the voxel hash and the registration map before the whole-cloud stages.
  const uint64_t points_added = acc.points_added();
  acc = VoxelAccumulator(options.accumulate);
  refiner = LocalMapRefiner(options.refine_options);
  // Frames with no points at all (a gas-only flight) give an empty map; frames
  // whose points were all filtered out are an error the user must see.
  if (world.size() == 0 && points_read > 0)
    return InvalidArgument("no valid points in any frame (all out of range?)");

  std::error_code ec;
  std::filesystem::create_directories(map_dir, ec);
  if (ec) return Internal("create " + map_dir.string() + ": " + ec.message());
  storage::PointGridOptions grid = options.grid;
  grid.source_voxel_size_m = options.accumulate.voxel_size_m;
  json stats = json::object();
  stats["accumulated_points"] = world.size();
  if (options.refine) {
    stats["refine"] = {{"frames", frames.size()}, {"rejected", rejected}};
    HAZMAP_RETURN_IF_ERROR(ingest::WriteTumTrajectory(map_dir / kRefinedTrajectory, refined));
  }
  if (options.keep_raw && options.denoise && world.size() > 0) {
    report("write", kAccumulateEnd, "writing " + std::to_string(world.size()) + " raw points");
    HAZMAP_RETURN_IF_ERROR(storage::WritePointGrid(map_dir / kRawPointsGrid, world, grid));
    lap("write_raw");
  }
  if (options.denoise && world.size() > 0) {
    Result<DenoiseStats> d = DenoiseByDensityGradient(world, options.denoise_options,
                                                      within("denoise", kRawWriteEnd, kDenoiseEnd));
    if (!d.ok()) return d.status();
    stages.push_back("denoise");
    lap("denoise");
    stats["denoise"] = {
        {"outer_voxels", d->outer_voxels}, {"moved", d->moved}, {"mean_shift_m", d->mean_shift_m}};
  }
  if (options.remove_outliers && world.size() > 1) {
    Result<OutlierStats> s = RemoveStatisticalOutliers(
        world, options.outliers, within("outliers", kDenoiseEnd, kOutliersEnd));
    if (!s.ok()) return s.status();
    stages.push_back("outliers");
    lap("outliers");
    stats["outliers"] = {
        {"removed", s->removed}, {"threshold_m", s->threshold_m}, {"sampled", s->sampled}};
  }
  if (options.normals && world.size() > 0) {
    std::vector<Eigen::Vector3d> viewpoints;
    viewpoints.reserve(refined.size());
    for (const StampedPose& p : refined) viewpoints.push_back(p.T_world_lidar.translation());
    Result<NormalStats> n = EstimateNormals(world, viewpoints, options.normal_options,
                                            within("normals", kOutliersEnd, kNormalsEnd));
    if (!n.ok()) return n.status();
    stages.push_back("normals");
    lap("normals");
    stats["normals"] = {{"fitted", n->fitted}, {"flipped", n->flipped}};
  }
  // The stages that index the points are done: fusion and the grids get the
  // scratch memory they kept.
  FreeKeptHugeBlocks();
  std::error_code exists_ec;
  bool labelled = false;
  if (options.fusion && world.size() > 0 &&
      std::filesystem::exists(raw_dir / "camera" / "stamps.csv", exists_ec)) {
    // The label grid's voxels are known before fusion, so fusion can record
    // which images saw each voxel best (the evidence).
    Result<PointVoxels> voxels = VoxelizePoints(world, options.labels.voxel_m);
    if (!voxels.ok()) return voxels.status();
    VoxelViews views(world, *voxels, options.labels.views_per_voxel,
                     options.fusion_options.fusion.best_distance_m,
                     options.fusion_options.fusion.distance_falloff_m);
    ImageFusionStats fs;
    Result<FusedPoints> fused = FuseSessionImages(
        raw_dir, frames, map_dir, world, options.fusion_options,
        within("fusion", kNormalsEnd, kFusionEnd), &fs,
        [&](size_t image, const CameraModel& camera, const Eigen::Isometry3d& T_world_camera,
            const std::vector<uint32_t>& visible) {
          views.Add(int32_t(image), camera, T_world_camera, visible);
        });
    if (!fused.ok()) return fused.status();
    if (fs.images > 0) {
      world.rgb = std::move(fused->colour_weighted);
      world.label = std::move(fused->label);
      world.label_confidence = std::move(fused->label_confidence);
      stages.push_back("fusion");
    }
    lap("fusion");
    stats["fusion"] = {{"images", fs.images},
                       {"skipped", fs.skipped},
                       {"depth_fallback", fs.depth_fallback},
                       {"seen", fs.seen},
                       {"visible_pairs", fs.visible}};
    if (fs.images > 0) {
      Result<LabelMap> labels = BuildLabelMap(world, *voxels, views.Release(), options.labels,
                                              within("labels", kFusionEnd, kLabelsEnd));
      if (!labels.ok()) return labels.status();
      *voxels = {};
      Result<std::vector<ingest::SurfaceClass>> classes = ingest::ReadSurfaceClasses(raw_dir);
      if (!classes.ok()) return classes.status();
      LabelManifest manifest;
      manifest.voxel_m = labels->voxel_m;
      manifest.classes = *classes;
      for (const LabelInstance& i : labels->instances)
        manifest.instances.push_back({i, ClassName(*classes, i.label)});
      if (options.evidence) {
        Result<SessionCameras> cameras = LoadSessionCameras(raw_dir, frames, map_dir);
        if (!cameras.ok()) return cameras.status();
        std::vector<std::vector<uint32_t>> selections(labels->instances.size());
        for (uint32_t v = 0; v < labels->voxels.size(); ++v)
          if (const uint32_t id = labels->voxels[v].instance) selections[id - 1].push_back(v);
        Result<std::vector<std::vector<ImageEvidence>>> evidence =
            CollectEvidence(raw_dir, *cameras, *labels, selections, options.evidence_options,
                            within("evidence", kLabelsEnd, kEvidenceEnd));
        if (!evidence.ok()) return evidence.status();
        manifest.evidence = std::move(evidence).value();
      }
      HAZMAP_RETURN_IF_ERROR(WriteLabelLayer(map_dir, *labels, manifest));
      stages.push_back("labels");
      lap("labels");
      labelled = true;
      stats["labels"] = {{"voxels", labels->voxels.size()},
                         {"instances", labels->instances.size()}};
    }
  }
  std::optional<GasLayer> gas_layer;
  if (options.gas) {
    Result<std::optional<ingest::GasSession>> gas = ingest::ReadGasSession(raw_dir);
    if (!gas.ok()) return gas.status();
    if (*gas) {
      Result<GasLayer> layer =
          MapGas(**gas, options.refine ? refined : poses, world.size() > 0 ? &world : nullptr,
                 options.gas_options, within("gas", kEvidenceEnd, kGasEnd));
      if (!layer.ok()) return layer.status();
      HAZMAP_RETURN_IF_ERROR(WriteGasLayer(map_dir, *layer));
      stages.push_back("gas");
      lap("gas");
      json species = json::object();
      for (const SpeciesLayer& sp : layer->species)
        species[sp.name] = {{"hotspots", sp.hotspots.size()},
                            {"cells", sp.map.size()},
                            {"background", sp.map.background}};
      stats["gas"] = {{"readings", layer->stamp_s.size()}, {"species", species}};
      gas_layer = std::move(layer).value();
    }
  }
  if (cancelled()) return Cancelled("processing cancelled before writing the map");
  report("write", kGasEnd, "writing " + std::to_string(world.size()) + " points");
  HAZMAP_RETURN_IF_ERROR(storage::WritePointGrid(map_dir / kPointsGrid, world, grid));
  lap("write");
  stats["seconds"] = seconds;

  storage::MapRecord map;
  map.point_count = world.size();
  map.voxel_size_m = options.accumulate.voxel_size_m;
  map.bounds_min_m = Lo(world);
  map.bounds_max_m = Hi(world);
  if (world.has_intensity()) map.attributes.push_back("intensity");
  if (world.has_normal()) map.attributes.push_back("normal");
  if (world.has_rgb()) map.attributes.push_back("rgb");
  if (world.has_label()) {
    map.attributes.push_back("label");
    map.attributes.push_back("label_confidence");
  }
  map.file = kPointsGridFile;
  const json manifest = {
      {"format", "hazmap-map/1"},
      {"stages", stages},
      {"stats", stats},
      {"options", json::parse(ProcessOptionsToJson(options))},
      {"frames", frames.size()},
      {"points_in", points_added},
      {"points", world.size()},
      {"files",
       {{"points", kPointsGrid},
        {"points_raw", options.keep_raw && options.denoise ? kRawPointsGrid : ""},
        {"gas", gas_layer ? kGasManifest : ""},
        {"labels", labelled ? kLabelManifest : ""}}}};
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(map_dir / kMapManifest, manifest.dump(2) + "\n"));
  report("done", 1.0,
         std::to_string(world.size()) + " points from " + std::to_string(points_added) + " in " +
             std::to_string(frames.size()) + " frames");
  return map;
}

Result<std::shared_ptr<const storage::PointGrid>> OpenMapPoints(
    const std::filesystem::path& map_dir) {
  std::error_code ec;
  if (!std::filesystem::exists(map_dir / kPointsGrid, ec))
    return NotFound(map_dir.string() + " holds no map (no " + kPointsGrid +
                    "): write one with `hazmap process SESSION_DIR --out " + map_dir.string() +
                    "`");
  return storage::PointGrid::Open(map_dir / kPointsGrid);
}

}  // namespace hazmap::pipeline
