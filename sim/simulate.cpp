#include "sim/simulate.h"

#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>
#include <unordered_map>

#include "ingest/pcd.h"
#include "ingest/png.h"
#include "ingest/session.h"
#include "processing/core/voxel_key.h"
#include "sim/gas.h"
#include "sim/ihm_sample.h"
#include "sim/rng.h"
#include "sim/truth.h"
#include "storage/files.h"

namespace hazmap::sim {
namespace {

namespace fs = std::filesystem;
using Eigen::Vector3d;
using nlohmann::json;

// The SLAM estimate: the truth with a slowly growing drift and per-frame jitter.
std::vector<StampedPose> DriftedTrajectory(const std::vector<StampedPose>& truth,
                                           const SimulateOptions& o) {
  Rng rng = Rng::For(o.seed, 9);
  std::vector<StampedPose> out;
  Vector3d drift = Vector3d::Zero(), rate = Vector3d::Zero();
  double yaw = 0, yaw_rate = 0;
  const Vector3d origin = truth.front().T_world_lidar.translation();
  for (size_t k = 0; k < truth.size(); ++k) {
    if (k > 0) {
      const double ds =
          (truth[k].T_world_lidar.translation() - truth[k - 1].T_world_lidar.translation()).norm();
      const double keep = std::exp(-ds / 20.0), fresh = std::sqrt(1.0 - keep * keep);
      rate = keep * rate +
             fresh * o.drift_per_m * Vector3d(rng.Normal(), rng.Normal(), 0.3 * rng.Normal());
      yaw_rate = keep * yaw_rate + fresh * o.yaw_drift_rad_per_m * rng.Normal();
      drift += rate * ds;
      yaw += yaw_rate * ds;
    }
    Eigen::Isometry3d D = Eigen::Isometry3d::Identity();
    D.translate(origin + drift);
    D.rotate(Eigen::AngleAxisd(yaw, Vector3d::UnitZ()));
    D.translate(-origin);
    Eigen::Isometry3d J = Eigen::Isometry3d::Identity();
    J.translate(o.jitter_m * Vector3d(rng.Normal(), rng.Normal(), rng.Normal()));
    const Vector3d axis_angle = o.jitter_rad * Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
    if (axis_angle.norm() > 0)
      J.rotate(Eigen::AngleAxisd(axis_angle.norm(), axis_angle.normalized()));
    out.push_back({truth[k].stamp_s, D * truth[k].T_world_lidar * J});
  }
  return out;
}

// What the steps of a simulation share.
struct Run {
  const SimulateOptions& o;
  const fs::path& out;
  const Interrupter& interrupter;
  tbb::task_arena& arena;
  int threads;
  const Scene& scene;
  const Walk& walk;
  std::vector<StampedPose> truth_traj;  // one pose per lidar frame
  double t_first = 0, t_end = 0;        // the frames' span
  SimulateSummary& sum;
  GasField gas;
  json calib_camera;  // calibration.json's camera
};

// IMU and gas start this long before the first frame, s.
constexpr double kLeadS = 0.5;

// The share of the progress bar the images take (the frames take the rest).
double ImageShare(const SimulateOptions& o) { return o.camera ? 0.3 : 0.0; }

// The true pose of each lidar frame, from kLeadS into the walk.
std::vector<StampedPose> TrueTrajectory(const Walk& walk, const SimulateOptions& o) {
  std::vector<StampedPose> truth(o.frames);
  for (uint32_t k = 0; k < o.frames; ++k) {
    truth[k].stamp_s = walk.start_s() + kLeadS + k * o.lidar.frame_period_s;
    truth[k].T_world_lidar = walk.PoseAt(truth[k].stamp_s);
  }
  return truth;
}

// The distance walked over [t0, t1], in the horizontal, m.
double WalkLength(const Walk& walk, double t0, double t1) {
  double len = 0;
  for (double t = t0; t + 0.05 <= t1; t += 0.05)
    len += (walk.PoseAt(t + 0.05).translation() - walk.PoseAt(t).translation()).head<2>().norm();
  return len;
}

// The lidar frames, in parallel batches, and the truth of what they saw: the
// outliers and mixed pixels of each, and the observed surface (merged in
// frame order).
Status WriteLidarFrames(Run& r) {
  std::unordered_map<uint64_t, Eigen::Vector3f> observed;
  std::ofstream flags(r.out / kTruthDir / "point_flags.csv");
  flags << "frame,index,kind\n";
  const uint32_t batch = 4 * uint32_t(r.threads);
  const double image_share = ImageShare(r.o);
  for (uint32_t b0 = 0; b0 < r.o.frames; b0 += batch) {
    if (r.interrupter.cancelled()) return Cancelled("simulation cancelled");
    const uint32_t b1 = std::min(r.o.frames, b0 + batch);
    std::vector<LidarFrame> frames(b1 - b0);
    std::vector<Status> status(b1 - b0);
    r.arena.execute([&] {
      tbb::parallel_for(b0, b1, [&](uint32_t k) {
        frames[k - b0] =
            ScanFrame(r.scene, r.walk, r.o.lidar, k, r.truth_traj[k].stamp_s, r.o.seed);
        status[k - b0] = ingest::WritePcdBinary(r.out / ingest::NumberedPath("lidar", k, ".pcd"),
                                                frames[k - b0].cloud);
      });
    });
    for (uint32_t k = b0; k < b1; ++k) {
      HAZMAP_RETURN_IF_ERROR(status[k - b0]);
      const LidarFrame& f = frames[k - b0];
      r.sum.points += f.cloud.size();
      r.sum.outliers += f.outlier.size();
      r.sum.mixed += f.mixed.size();
      for (uint32_t i : f.outlier) flags << k << ',' << i << ",outlier\n";
      for (uint32_t i : f.mixed) flags << k << ',' << i << ",mixed\n";
      for (const Eigen::Vector3f& p : f.surface_world_m)
        observed.try_emplace(VoxelKeyOf(p, r.o.observed_surface_voxel_m), p);
    }
    r.interrupter.progress((1.0 - image_share) * 0.95 * b1 / r.o.frames,
                           "frame " + std::to_string(b1) + "/" + std::to_string(r.o.frames));
  }
  flags.close();
  if (!flags) return Internal("writing truth/point_flags.csv failed");
  r.sum.frames = r.o.frames;
  r.sum.observed_surface_points = observed.size();
  {
    std::vector<std::pair<uint64_t, Eigen::Vector3f>> sorted(observed.begin(), observed.end());
    observed.clear();
    std::sort(sorted.begin(), sorted.end(),
              [](const auto& a, const auto& b) { return a.first < b.first; });
    PointCloud surface;
    surface.xyz_m.reserve(sorted.size());
    for (const auto& [key, p] : sorted) surface.xyz_m.push_back(p);
    HAZMAP_RETURN_IF_ERROR(
        ingest::WritePcdBinary(r.out / kTruthDir / "observed_surface.pcd", surface));
  }
  return Status::Ok();
}

// Camera images, label masks and their truth, and the classes.
Status WriteCameraImages(Run& r) {
  const CameraModel& cam = r.o.camera_model;
  std::vector<double> stamps;
  for (double t = r.t_first + cam.offset_s; t < r.t_end; t += 1.0 / cam.rate_hz)
    stamps.push_back(t);
  std::string stamps_csv = "index,stamp\n";
  char line[64];
  for (size_t j = 0; j < stamps.size(); ++j) {
    std::snprintf(line, sizeof line, "%zu,%.6f\n", j, stamps[j]);
    stamps_csv += line;
  }
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(r.out / "camera/stamps.csv", stamps_csv));
  const size_t ibatch = size_t(r.threads);
  for (size_t j0 = 0; j0 < stamps.size(); j0 += ibatch) {
    if (r.interrupter.cancelled()) return Cancelled("simulation cancelled");
    const size_t j1 = std::min(stamps.size(), j0 + ibatch);
    std::vector<Status> status(j1 - j0);
    r.arena.execute([&] {
      tbb::parallel_for(j0, j1, [&](size_t j) {
        const Eigen::Isometry3d T = r.walk.PoseAt(stamps[j]) * cam.T_lidar_camera;
        CameraImage img = RenderImage(r.scene, cam, T, r.o.segmenter, j, r.o.seed);
        for (size_t px = 0; px < img.rgb.size(); px += 3) std::swap(img.rgb[px], img.rgb[px + 2]);
        using ingest::PngPixels;
        const int w = cam.width, h = cam.height;
        Status s = ingest::WritePng(r.out / ingest::NumberedPath("camera", j, ".png"), w, h,
                                    PngPixels::kBgr8, img.rgb.data());
        if (s.ok())
          s = ingest::WritePng(r.out / ingest::NumberedPath("labels", j, ".png"), w, h,
                               PngPixels::kGray16, img.mask.data());
        if (s.ok())
          s = ingest::WritePng(r.out / ingest::NumberedPath("labels", j, "_conf.png"), w, h,
                               PngPixels::kGray8, img.confidence.data());
        if (s.ok())
          s = ingest::WritePng(r.out / ingest::NumberedPath("truth/labels", j, ".png"), w, h,
                               PngPixels::kGray16, img.class_id.data());
        status[j - j0] = s;
      });
    });
    for (const Status& s : status) HAZMAP_RETURN_IF_ERROR(s);
    const double image_share = ImageShare(r.o);
    r.interrupter.progress(0.95 * ((1.0 - image_share) + image_share * j1 / stamps.size()),
                           "image " + std::to_string(j1) + "/" + std::to_string(stamps.size()));
  }
  r.sum.images = uint32_t(stamps.size());
  r.calib_camera = {
      {"width", cam.width},
      {"height", cam.height},
      {"fx", cam.fx},
      {"fy", cam.fy},
      {"cx", cam.cx},
      {"cy", cam.cy},
      {"distortion", {{"model", "radtan"}, {"coeffs", {cam.k1, cam.k2, cam.p1, cam.p2}}}},
      {"rate_hz", cam.rate_hz}};
  json classes = json::array();
  for (const ClassInfo& c : Classes())
    classes.push_back({{"id", c.id},
                       {"name", c.name},
                       {"color",
                        {int(std::lround(255 * c.color[0])), int(std::lround(255 * c.color[1])),
                         int(std::lround(255 * c.color[2]))}}});
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(r.out / "classes.json", classes.dump(2) + "\n"));
  return Status::Ok();
}

// imu.csv.
Status WriteImu(Run& r) {
  std::string csv = "stamp,ax,ay,az,gx,gy,gz\n";
  char line[256];
  for (const ImuSample& s : SimulateImu(r.walk, r.o.imu_model, r.o.seed)) {
    if (s.stamp_s < r.t_first - kLeadS || s.stamp_s > r.t_end) continue;
    std::snprintf(line, sizeof line, "%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f\n", s.stamp_s,
                  s.accel_mps2.x(), s.accel_mps2.y(), s.accel_mps2.z(), s.gyro_rad_s.x(),
                  s.gyro_rad_s.y(), s.gyro_rad_s.z());
    csv += line;
    ++r.sum.imu_samples;
  }
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(r.out / "imu.csv", csv));
  return Status::Ok();
}

// The gas sources (truth) and what the lagging sensor read (gas.csv).
Status WriteGas(Run& r) {
  r.gas = PlaceGasSources(r.scene, r.walk, r.o.gas_sources, r.o.seed);
  Rng rng = Rng::For(r.o.seed, 10);
  std::vector<LaggedSensor> sensors;
  for (const auto& [name, level] : r.gas.background_ppm) sensors.emplace_back(r.o.gas_t90_s, level);
  std::string csv = "stamp";
  for (const auto& [name, level] : r.gas.background_ppm) csv += "," + name + "_ppm";
  csv += ",temperature_C,humidity_pct\n";
  const double dt = Walk::kSamplePeriod_s;
  double next_reading = r.t_first - kLeadS;
  char cell[64];
  for (double t = r.walk.start_s(); t <= r.t_end; t += dt) {
    const Eigen::Isometry3d T = r.walk.PoseAt(t);
    const Vector3d inlet = T * r.o.gas_inlet_lidar_m;
    for (size_t s = 0; s < sensors.size(); ++s)
      sensors[s].Step(r.gas.Concentration(r.scene, r.gas.background_ppm[s].first, inlet, t), dt);
    if (t + 1e-9 < next_reading) continue;
    std::snprintf(cell, sizeof cell, "%.3f", t);
    csv += cell;
    for (LaggedSensor& s : sensors) {
      const double y =
          std::max(0.0, s.value() + rng.Normal() * (r.o.gas_noise_ppm + 0.02 * s.value()));
      std::snprintf(cell, sizeof cell, ",%.3f", y);
      csv += cell;
    }
    std::snprintf(cell, sizeof cell, ",%.2f,%.1f\n", 19.0 + 0.5 * rng.Normal(),
                  55.0 + 2.0 * rng.Normal());
    csv += cell;
    ++r.sum.gas_readings;
    next_reading += 1.0;
  }
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(r.out / "gas.csv", csv));
  HAZMAP_RETURN_IF_ERROR(
      storage::WriteFileAtomic(r.out / kTruthDir / "gas.json", GasFieldJson(r.gas)));
  return Status::Ok();
}

// The drifted and the true trajectory, and calibration.json.
Status WriteTrajectoriesAndCalibration(Run& r) {
  HAZMAP_RETURN_IF_ERROR(
      ingest::WriteTumTrajectory(r.out / "trajectory.txt", DriftedTrajectory(r.truth_traj, r.o)));
  HAZMAP_RETURN_IF_ERROR(
      ingest::WriteTumTrajectory(r.out / kTruthDir / "trajectory.txt", r.truth_traj));
  Eigen::Isometry3d T_lidar_imu = Eigen::Isometry3d::Identity();
  T_lidar_imu.translation() = r.o.imu_model.t_lidar_imu_m;
  json calib = {{"lidar",
                 {{"model", "Livox MID-360 (simulated)"},
                  {"fov_deg",
                   {{"horizontal", 360},
                    {"vertical_min", r.o.lidar.elevation_min_deg},
                    {"vertical_max", r.o.lidar.elevation_max_deg}}},
                  {"range_m", {{"min", r.o.lidar.min_range_m}, {"max", r.o.lidar.max_range_m}}},
                  {"frame_period_s", r.o.lidar.frame_period_s}}},
                {"T_lidar_imu", ingest::RowMajor16(T_lidar_imu)}};
  if (r.o.camera) {
    calib["camera"] = r.calib_camera;
    calib["T_lidar_camera"] = ingest::RowMajor16(r.o.camera_model.T_lidar_camera);
  }
  if (r.o.gas)
    calib["gas"] = {
        {"inlet_position_m",
         {r.o.gas_inlet_lidar_m.x(), r.o.gas_inlet_lidar_m.y(), r.o.gas_inlet_lidar_m.z()}},
        {"t90_s", r.o.gas_t90_s},
        {"rate_hz", 1.0}};
  HAZMAP_RETURN_IF_ERROR(
      storage::WriteFileAtomic(r.out / "calibration.json", calib.dump(2) + "\n"));
  return Status::Ok();
}

// The scene and the simulation's settings, in truth/.
Status WriteSceneTruth(Run& r) {
  HAZMAP_RETURN_IF_ERROR(WriteSceneJson(r.out / kTruthDir / "scene.json", r.scene));
  const json sim = {{"format", "hazmap-sim-truth/1"},
                    {"preset", r.o.preset},
                    {"seed", r.o.seed},
                    {"frames", r.o.frames},
                    {"walk_length_m", r.sum.walk_length_m},
                    {"observed_surface_voxel_m", r.o.observed_surface_voxel_m},
                    {"lidar",
                     {{"points_per_frame", r.o.lidar.points_per_frame},
                      {"min_range_m", r.o.lidar.min_range_m},
                      {"max_range_m", r.o.lidar.max_range_m},
                      {"elevation_min_deg", r.o.lidar.elevation_min_deg},
                      {"elevation_max_deg", r.o.lidar.elevation_max_deg},
                      {"range_noise_m", r.o.lidar.range_noise_m},
                      {"outlier_share", r.o.lidar.outlier_share}}},
                    {"trajectory_error",
                     {{"drift_per_m", r.o.drift_per_m},
                      {"yaw_drift_rad_per_m", r.o.yaw_drift_rad_per_m},
                      {"jitter_m", r.o.jitter_m},
                      {"jitter_rad", r.o.jitter_rad}}}};
  HAZMAP_RETURN_IF_ERROR(
      storage::WriteFileAtomic(r.out / kTruthDir / "simulation.json", sim.dump(2) + "\n"));
  return Status::Ok();
}

// session.json (it hashes every other file, so it comes last) and the ship's
// documents, which come from elsewhere than the rig and are not part of it.
Status WriteSessionAndIhm(Run& r) {
  ingest::SessionManifest m;
  m.ship = "sim-" + r.o.preset + "-" + std::to_string(r.o.seed);
  m.session = "walk-" + std::to_string(r.o.seed);
  m.rig = "hazmap simulated rig (MID-360 lidar, RGB camera, IMU, gas sensor)";
  m.started = ingest::Iso8601Utc(r.t_first);
  if (r.o.gas) {
    for (const auto& [name, level] : r.gas.background_ppm) m.gas_columns[name + "_ppm"] = "ppm";
    m.gas_columns["temperature_C"] = "degC";
    m.gas_columns["humidity_pct"] = "%";
  }
  r.interrupter.progress(0.97, "hashing files for session.json");
  HAZMAP_RETURN_IF_ERROR(ingest::WriteSessionJson(r.out, m));
  Truth truth;
  truth.preset = r.o.preset;
  truth.seed = r.o.seed;
  truth.scene = r.scene;
  truth.has_gas = r.o.gas;
  truth.gas = r.gas;
  HAZMAP_RETURN_IF_ERROR(WriteSampleIhm(truth, r.out));
  return Status::Ok();
}

}  // namespace

Result<SimulateOptions> PresetOptions(const std::string& preset) {
  SimulateOptions o;
  o.preset = preset;
  if (preset == "tiny") {
    o.frames = 100;
    o.ship.length_m = 18;
    o.ship.beam_m = 10;
    o.camera_model.rate_hz = 2.0;
  } else if (preset == "small") {
    o.frames = 1000;
    o.ship.length_m = 24;
    o.ship.beam_m = 12;
    o.camera_model.rate_hz = 2.0;
  } else if (preset == "ship") {
    o.frames = 19380;
    o.ship.length_m = 60;
    o.ship.beam_m = 16;
    o.ship.decks = 3;
    o.camera_model.rate_hz = 1.0;
    o.gas_sources = 2;
    o.observed_surface_voxel_m = 0.05;  // keeps the truth voxel set within a few GB
  } else {
    return InvalidArgument("unknown preset '" + preset + "' (use tiny, small or ship)");
  }
  return o;
}

Result<SimulateSummary> Simulate(const SimulateOptions& o, const fs::path& out,
                                 const Interrupter& interrupter) {
  if (o.frames == 0) return InvalidArgument("--frames must be at least 1");
  std::error_code ec;
  if (fs::exists(out, ec))
    return FailedPrecondition(out.string() + " already exists; choose a new --out directory");
  for (const char* d : {"lidar", "truth"}) fs::create_directories(out / d, ec);
  if (o.camera)
    for (const char* d : {"camera", "labels", "truth/labels"}) fs::create_directories(out / d, ec);
  if (ec) return Internal("create " + out.string() + ": " + ec.message());

  const int threads =
      o.threads > 0 ? o.threads : int(std::max(1u, std::thread::hardware_concurrency()));
  tbb::task_arena arena(threads);
  SimulateSummary sum;

  interrupter.progress(0.0, "building the ship");
  const ShipLayout layout = GenerateShip(o.ship, o.seed);
  sum.primitives = layout.scene.primitives.size();
  sum.compartments = layout.scene.compartments.size();
  WalkOptions wo = o.walk;
  wo.duration_s = kLeadS + o.frames * o.lidar.frame_period_s + 1.0;
  const Walk walk = Walk::Plan(layout.tour, wo, o.seed);
  sum.duration_s = o.frames * o.lidar.frame_period_s;

  Run r{o, out, interrupter, arena, threads, layout.scene, walk, TrueTrajectory(walk, o),
        0, 0,   sum,         {},    {}};
  r.t_first = r.truth_traj.front().stamp_s;
  r.t_end = r.truth_traj.back().stamp_s + o.lidar.frame_period_s;
  sum.walk_length_m = WalkLength(walk, r.t_first, r.t_end);

  HAZMAP_RETURN_IF_ERROR(WriteLidarFrames(r));
  if (o.camera) HAZMAP_RETURN_IF_ERROR(WriteCameraImages(r));
  interrupter.progress(0.96, "imu and gas");
  if (o.imu) HAZMAP_RETURN_IF_ERROR(WriteImu(r));
  if (o.gas) HAZMAP_RETURN_IF_ERROR(WriteGas(r));
  HAZMAP_RETURN_IF_ERROR(WriteTrajectoriesAndCalibration(r));
  HAZMAP_RETURN_IF_ERROR(WriteSceneTruth(r));
  HAZMAP_RETURN_IF_ERROR(WriteSessionAndIhm(r));
  interrupter.progress(1.0, "done");
  return sum;
}

}  // namespace hazmap::sim
