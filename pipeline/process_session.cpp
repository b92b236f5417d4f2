#include "pipeline/process_session.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <memory>
#include <optional>

#include "ingest/gas.h"
#include "ingest/imu.h"
#include "ingest/session.h"
#include "pipeline/frame_loop.h"
#include "pipeline/label_layer.h"
#include "processing/core/huge_pages.h"
#include "storage/files.h"

namespace hazmap::pipeline {
namespace {

using nlohmann::json;

// What the stages share: the session's inputs, read once, and what each stage
// leaves for the next.
struct SessionContext {
  SessionContext(std::filesystem::path raw, std::filesystem::path map,
                 const std::vector<storage::FrameRecord>& session_frames,
                 const ProcessOptions& process_options)
      : raw_dir(std::move(raw)),
        map_dir(std::move(map)),
        frames(session_frames),
        options(process_options) {}

  const std::filesystem::path raw_dir, map_dir;
  const std::vector<storage::FrameRecord>& frames;
  const ProcessOptions& options;
  std::optional<std::vector<reconstruction::ImuMotionSample>> imu;  // lidar axes

  // From the frames stage on.
  PointCloud world;                 // the map's points, world frame
  std::vector<StampedPose> placed;  // per frame: refined, or the input's
  // The frames and the trajectory as stored (trajectory_refined.txt when
  // refined): fusion and evidence place the images exactly as later queries,
  // which read the file, do.
  SessionPoses poses;
  uint64_t points_read = 0, points_added = 0;

  // Between fusion and the label grids: the label voxels of the points and
  // the images that saw each best.
  std::optional<fusion::PointVoxels> voxels;
  std::unique_ptr<fusion::VoxelViews> views;
  std::optional<SessionCameras> cameras;
  size_t fused_images = 0;

  // map.json.
  std::vector<std::string> stages;  // as run
  bool Ran(std::string_view stage) const {
    return std::find(stages.begin(), stages.end(), stage) != stages.end();
  }
  json stats = json::object();
  json seconds = json::object();  // wall time per stage
};

// Where a stage's progress goes: its share [from, to] of the job.
struct StageProgress {
  const JobProgress& job;
  const char* name;  // as the job's watchers see it
  double from, to;

  // The stage's progress, or that of its part [a, b] under the part's name.
  Interrupter Within(double a = 0, double b = 1, const char* part = nullptr) const {
    Interrupter i;
    i.is_cancelled = job.is_cancelled;
    const double lo = from + (to - from) * a, hi = from + (to - from) * b;
    i.on_progress = [this, lo, hi, shown = part ? part : name](double f, std::string_view msg) {
      if (job.report) job.report(shown, lo + (hi - lo) * f, msg);
    };
    return i;
  }
  bool cancelled() const { return job.is_cancelled && job.is_cancelled(); }
};

// A stage: map.json's name for its seconds, the name its progress goes by,
// the job fraction at which it ends, whether it runs for this context, and
// its work.
struct Stage {
  const char* name;
  const char* progress_name;
  double end_fraction;
  bool (*runs)(const SessionContext&);
  Status (*run)(SessionContext&, const StageProgress&);
};

bool HasPoints(const SessionContext& c) { return c.world.size() > 0; }

Status ReadFrames(SessionContext& c, const StageProgress& progress) {
  FrameLoop loop(c.raw_dir, c.frames, c.imu, c.options);
  HAZMAP_ASSIGN_OR_RETURN(FrameLoopResult frames, loop.Run(progress.Within()));
  c.world = std::move(frames.world_m);
  c.placed = std::move(frames.placed);
  c.points_read = frames.points_read;
  c.points_added = frames.points_added;
  if (c.options.deskew) c.stages.push_back("deskew");
  if (c.options.refine) c.stages.push_back("refine");
  c.stages.push_back("accumulate");
  // Frames with no points at all (a gas-only flight) give an empty map; frames
  // whose points were all filtered out are an error the user must see.
  if (c.world.size() == 0 && c.points_read > 0)
    return InvalidArgument("no valid points in any frame (all out of range?)");

  std::error_code ec;
  std::filesystem::create_directories(c.map_dir, ec);
  if (ec) return Internal("create " + c.map_dir.string() + ": " + ec.message());
  c.stats["accumulated_points"] = c.world.size();
  c.poses.raw_dir = c.raw_dir;
  c.poses.frames = c.frames;
  if (!c.options.refine) {
    c.poses.trajectory = std::make_shared<const TrajectoryInterpolator>(c.placed);
    return Status::Ok();
  }
  c.stats["refine"] = {{"frames", c.frames.size()}, {"rejected", frames.rejected}};
  const std::string tum = ingest::FormatTumTrajectory(c.placed);
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(c.map_dir / kRefinedTrajectory, tum));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> stored,
                          ingest::ParseTumTrajectory(tum, kRefinedTrajectory));
  c.poses.trajectory = std::make_shared<const TrajectoryInterpolator>(std::move(stored));
  c.poses.refined_trajectory = true;
  return Status::Ok();
}

storage::PointGridOptions GridOptions(const ProcessOptions& o) {
  storage::PointGridOptions grid = o.grid;
  grid.source_voxel_size_m = o.accumulate.voxel_size_m;
  return grid;
}

bool KeepsRaw(const SessionContext& c) {
  return c.options.keep_raw && c.options.denoise && HasPoints(c);
}
Status WriteRaw(SessionContext& c, const StageProgress& progress) {
  progress.Within().progress(0, "writing " + std::to_string(c.world.size()) + " raw points");
  return storage::WritePointGrid(c.map_dir / kRawPointsGrid, c.world, GridOptions(c.options));
}

bool Denoises(const SessionContext& c) { return c.options.denoise && HasPoints(c); }
Status Denoise(SessionContext& c, const StageProgress& progress) {
  HAZMAP_ASSIGN_OR_RETURN(reconstruction::DenoiseStats d,
                          reconstruction::DenoiseByDensityGradient(
                              c.world, c.options.denoise_options, progress.Within()));
  c.stages.push_back("denoise");
  c.stats["denoise"] = {
      {"outer_voxels", d.outer_voxels}, {"moved", d.moved}, {"mean_shift_m", d.mean_shift_m}};
  return Status::Ok();
}

bool RemovesOutliers(const SessionContext& c) {
  return c.options.remove_outliers && c.world.size() > 1;
}
Status RemoveOutliers(SessionContext& c, const StageProgress& progress) {
  HAZMAP_ASSIGN_OR_RETURN(
      reconstruction::OutlierStats s,
      reconstruction::RemoveStatisticalOutliers(c.world, c.options.outliers, progress.Within()));
  c.stages.push_back("outliers");
  c.stats["outliers"] = {
      {"removed", s.removed}, {"threshold_m", s.threshold_m}, {"sampled", s.sampled}};
  return Status::Ok();
}

bool EstimatesNormals(const SessionContext& c) { return c.options.normals && HasPoints(c); }
Status EstimateNormals(SessionContext& c, const StageProgress& progress) {
  std::vector<Eigen::Vector3d> viewpoints;
  viewpoints.reserve(c.placed.size());
  for (const StampedPose& p : c.placed) viewpoints.push_back(p.T_world_lidar.translation());
  HAZMAP_ASSIGN_OR_RETURN(reconstruction::NormalStats n,
                          reconstruction::EstimateNormals(
                              c.world, viewpoints, c.options.normal_options, progress.Within()));
  c.stages.push_back("normals");
  c.stats["normals"] = {{"fitted", n.fitted}, {"flipped", n.flipped}};
  return Status::Ok();
}

bool Fuses(const SessionContext& c) {
  std::error_code ec;
  return c.options.fusion && HasPoints(c) &&
         std::filesystem::exists(c.raw_dir / "camera" / "stamps.csv", ec);
}
Status FuseImages(SessionContext& c, const StageProgress& progress) {
  const ProcessOptions& o = c.options;
  HAZMAP_ASSIGN_OR_RETURN(c.poses.fov, ingest::ReadLidarFov(c.raw_dir));
  // The label grid's voxels are known before fusion, so fusion can record
  // which images saw each voxel best (the evidence).
  HAZMAP_ASSIGN_OR_RETURN(c.voxels, fusion::VoxelizePoints(c.world, o.labels.voxel_m));
  c.views = std::make_unique<fusion::VoxelViews>(c.world, *c.voxels, o.labels.views_per_voxel,
                                                 o.fusion_options.fusion.best_distance_m,
                                                 o.fusion_options.fusion.distance_falloff_m);
  HAZMAP_ASSIGN_OR_RETURN(c.cameras, LoadSessionCameras(c.poses));
  ImageFusionStats fs;
  HAZMAP_ASSIGN_OR_RETURN(
      fusion::FusedPoints fused,
      FuseSessionImages(
          c.poses, *c.cameras, c.world, o.fusion_options, progress.Within(), &fs,
          [&](size_t image, const CameraModel& camera, const Eigen::Isometry3d& T_world_camera,
              const std::vector<uint32_t>& visible) {
            c.views->Add(int32_t(image), camera, T_world_camera, visible);
          }));
  if (fs.images > 0) {
    c.world.rgb = std::move(fused.colour_weighted);
    c.world.label = std::move(fused.label);
    c.world.label_confidence = std::move(fused.label_confidence);
    c.stages.push_back("fusion");
  }
  c.fused_images = fs.images;
  c.stats["fusion"] = {{"images", fs.images},
                       {"skipped", fs.skipped},
                       {"depth_fallback", fs.depth_fallback},
                       {"seen", fs.seen},
                       {"visible_pairs", fs.visible}};
  return Status::Ok();
}

bool BuildsLabels(const SessionContext& c) { return c.fused_images > 0; }
// The 5 cm label and colour grids, their instances and (with evidence) the
// images that show each instance best.
Status BuildLabels(SessionContext& c, const StageProgress& progress) {
  const ProcessOptions& o = c.options;
  HAZMAP_ASSIGN_OR_RETURN(fusion::LabelMap labels,
                          fusion::BuildLabelMap(c.world, *c.voxels, c.views->Release(), o.labels,
                                                progress.Within(0, 0.5)));
  c.voxels.reset();
  c.views.reset();
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ingest::SurfaceClass> classes,
                          ingest::ReadSurfaceClasses(c.raw_dir));
  LabelManifest manifest;
  manifest.voxel_m = labels.voxel_m;
  manifest.classes = classes;
  for (const fusion::LabelInstance& i : labels.instances)
    manifest.instances.push_back({i, ClassName(classes, i.label)});
  if (o.evidence) {
    std::vector<std::vector<uint32_t>> selections(labels.instances.size());
    for (uint32_t v = 0; v < labels.voxels.size(); ++v)
      if (const uint32_t id = labels.voxels[v].instance) selections[id - 1].push_back(v);
    HAZMAP_ASSIGN_OR_RETURN(
        manifest.evidence,
        CollectEvidence(c.raw_dir, *c.cameras, labels, selections, o.evidence_options,
                        progress.Within(0.5, 1, "evidence")));
  }
  HAZMAP_RETURN_IF_ERROR(WriteLabelLayer(c.map_dir, labels, manifest));
  c.stages.push_back("labels");
  c.stats["labels"] = {{"voxels", labels.voxels.size()}, {"instances", labels.instances.size()}};
  return Status::Ok();
}

bool MapsGas(const SessionContext& c) {
  std::error_code ec;
  return c.options.gas && std::filesystem::exists(c.raw_dir / "gas.csv", ec);
}
Status MapGasLayer(SessionContext& c, const StageProgress& progress) {
  HAZMAP_ASSIGN_OR_RETURN(std::optional<ingest::GasSession> gas, ingest::ReadGasSession(c.raw_dir));
  if (!gas) return Status::Ok();
  HAZMAP_ASSIGN_OR_RETURN(GasLayer layer, MapGas(*gas, c.placed, HasPoints(c) ? &c.world : nullptr,
                                                 c.options.gas_options, progress.Within()));
  HAZMAP_RETURN_IF_ERROR(WriteGasLayer(c.map_dir, layer));
  c.stages.push_back("gas");
  json species = json::object();
  for (const SpeciesLayer& sp : layer.species)
    species[sp.name] = {{"hotspots", sp.hotspots.size()},
                        {"cells", sp.map.size()},
                        {"background", sp.map.background}};
  c.stats["gas"] = {{"readings", layer.stamp_s.size()}, {"species", species}};
  return Status::Ok();
}

bool Always(const SessionContext&) { return true; }
Status WritePoints(SessionContext& c, const StageProgress& progress) {
  if (progress.cancelled()) return Cancelled("processing cancelled before writing the map");
  progress.Within().progress(0, "writing " + std::to_string(c.world.size()) + " points");
  return storage::WritePointGrid(c.map_dir / kPointsGrid, c.world, GridOptions(c.options));
}

// The job's stages in order, with the job fraction at which each ends. Those
// before the scratch memory is released index the points.
constexpr Stage kPointStages[] = {
    {"frames", "accumulate", 0.6, Always, ReadFrames},
    {"write_raw", "write", 0.65, KeepsRaw, WriteRaw},
    {"denoise", "denoise", 0.82, Denoises, Denoise},
    {"outliers", "outliers", 0.89, RemovesOutliers, RemoveOutliers},
    {"normals", "normals", 0.91, EstimatesNormals, EstimateNormals},
};
constexpr Stage kLayerStages[] = {
    {"fusion", "fusion", 0.945, Fuses, FuseImages},
    {"labels", "labels", 0.955, BuildsLabels, BuildLabels},
    {"gas", "gas", 0.96, MapsGas, MapGasLayer},
    {"write", "write", 1.0, Always, WritePoints},
};

// Runs those of `stages` that apply, in order from the job fraction `from`,
// recording each one's seconds.
template <size_t N>
Status RunStages(SessionContext& c, const Stage (&stages)[N], double& from,
                 const JobProgress& job) {
  for (const Stage& stage : stages) {
    const double to = stage.end_fraction;
    if (stage.runs(c)) {
      const auto start = std::chrono::steady_clock::now();
      HAZMAP_RETURN_IF_ERROR(stage.run(c, StageProgress{job, stage.progress_name, from, to}));
      c.seconds[stage.name] =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    }
    from = to;
  }
  return Status::Ok();
}

storage::MapRecord MapRecordOf(const SessionContext& c) {
  storage::MapRecord map;
  map.point_count = c.world.size();
  map.voxel_size_m = c.options.accumulate.voxel_size_m;
  map.bounds_min_m = Eigen::Vector3d::Constant(1e300);
  map.bounds_max_m = Eigen::Vector3d::Constant(-1e300);
  for (const Eigen::Vector3f& p : c.world.xyz_m) {
    map.bounds_min_m = map.bounds_min_m.cwiseMin(p.cast<double>());
    map.bounds_max_m = map.bounds_max_m.cwiseMax(p.cast<double>());
  }
  if (c.world.has_intensity()) map.attributes.push_back("intensity");
  if (c.world.has_normal()) map.attributes.push_back("normal");
  if (c.world.has_rgb()) map.attributes.push_back("rgb");
  if (c.world.has_label()) {
    map.attributes.push_back("label");
    map.attributes.push_back("label_confidence");
  }
  map.file = kPointsGridFile;
  return map;
}

Status WriteManifest(const SessionContext& c) {
  json stats = c.stats;
  stats["seconds"] = c.seconds;
  const ProcessOptions& o = c.options;
  const json manifest = {{"format", "hazmap-map/1"},
                         {"stages", c.stages},
                         {"stats", stats},
                         {"options", json::parse(ProcessOptionsToJson(o))},
                         {"frames", c.frames.size()},
                         {"points_in", c.points_added},
                         {"points", c.world.size()},
                         {"files",
                          {{"points", kPointsGrid},
                           {"points_raw", o.keep_raw && o.denoise ? kRawPointsGrid : ""},
                           {"gas", c.Ran("gas") ? kGasManifest : ""},
                           {"labels", c.Ran("labels") ? kLabelManifest : ""}}}};
  return storage::WriteFileAtomic(c.map_dir / kMapManifest, manifest.dump(2) + "\n");
}

}  // namespace

Result<storage::MapRecord> ProcessSession(const std::filesystem::path& raw_dir,
                                          const std::vector<storage::FrameRecord>& frames,
                                          const std::filesystem::path& map_dir,
                                          const ProcessOptions& options,
                                          const JobProgress& progress) {
  HAZMAP_RETURN_IF_ERROR(options.Validate());
  if (frames.empty()) return InvalidArgument("session has no frames");
  SessionContext c(raw_dir, map_dir, frames, options);
  // With an IMU, each frame moves as the IMU says (processing/reconstruction/deskew.h).
  HAZMAP_ASSIGN_OR_RETURN(c.imu, ingest::ReadImuInLidarAxes(raw_dir));

  double fraction = 0;
  HAZMAP_RETURN_IF_ERROR(RunStages(c, kPointStages, fraction, progress));
  // The stages that index the points are done: fusion and the grids get the
  // scratch memory they kept.
  FreeKeptHugeBlocks();
  HAZMAP_RETURN_IF_ERROR(RunStages(c, kLayerStages, fraction, progress));

  HAZMAP_RETURN_IF_ERROR(WriteManifest(c));
  if (progress.report)
    progress.report("done", 1.0,
                    std::to_string(c.world.size()) + " points from " +
                        std::to_string(c.points_added) + " in " + std::to_string(frames.size()) +
                        " frames");
  return MapRecordOf(c);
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
