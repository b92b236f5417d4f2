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
  const Scene& scene = layout.scene;
  sum.primitives = scene.primitives.size();
  sum.compartments = scene.compartments.size();
  WalkOptions wo = o.walk;
  const double lead_s = 0.5;  // IMU and gas before the first frame
  wo.duration_s = lead_s + o.frames * o.lidar.frame_period_s + 1.0;
  const Walk walk = Walk::Plan(layout.tour, wo, o.seed);
  sum.duration_s = o.frames * o.lidar.frame_period_s;

  std::vector<StampedPose> truth_traj(o.frames);
  for (uint32_t k = 0; k < o.frames; ++k) {
    truth_traj[k].stamp_s = walk.start_s() + lead_s + k * o.lidar.frame_period_s;
    truth_traj[k].T_world_lidar = walk.PoseAt(truth_traj[k].stamp_s);
  }
  const double t_first = truth_traj.front().stamp_s;
  const double t_end = truth_traj.back().stamp_s + o.lidar.frame_period_s;
  {
    double len = 0;
    for (double t = t_first; t + 0.05 <= t_end; t += 0.05)
      len += (walk.PoseAt(t + 0.05).translation() - walk.PoseAt(t).translation()).head<2>().norm();
    sum.walk_length_m = len;
  }

  // Lidar frames, in parallel batches; truth merged in frame order.
  std::unordered_map<uint64_t, Eigen::Vector3f> observed;
  std::ofstream flags(out / kTruthDir / "point_flags.csv");
  flags << "frame,index,kind\n";
  const uint32_t batch = 4 * uint32_t(threads);
  const double image_share = o.camera ? 0.3 : 0.0;
  for (uint32_t b0 = 0; b0 < o.frames; b0 += batch) {
    if (interrupter.cancelled()) return Cancelled("simulation cancelled");
    const uint32_t b1 = std::min(o.frames, b0 + batch);
    std::vector<LidarFrame> frames(b1 - b0);
    std::vector<Status> status(b1 - b0);
    arena.execute([&] {
      tbb::parallel_for(b0, b1, [&](uint32_t k) {
        frames[k - b0] = ScanFrame(scene, walk, o.lidar, k, truth_traj[k].stamp_s, o.seed);
        status[k - b0] = ingest::WritePcdBinary(out / ingest::NumberedPath("lidar", k, ".pcd"),
                                                frames[k - b0].cloud);
      });
    });
    for (uint32_t k = b0; k < b1; ++k) {
      HAZMAP_RETURN_IF_ERROR(status[k - b0]);
      const LidarFrame& f = frames[k - b0];
      sum.points += f.cloud.size();
      sum.outliers += f.outlier.size();
      sum.mixed += f.mixed.size();
      for (uint32_t i : f.outlier) flags << k << ',' << i << ",outlier\n";
      for (uint32_t i : f.mixed) flags << k << ',' << i << ",mixed\n";
      for (const Eigen::Vector3f& p : f.surface_world_m)
        observed.try_emplace(VoxelKeyOf(p, o.observed_surface_voxel_m), p);
    }
    interrupter.progress((1.0 - image_share) * 0.95 * b1 / o.frames,
                         "frame " + std::to_string(b1) + "/" + std::to_string(o.frames));
  }
  flags.close();
  if (!flags) return Internal("writing truth/point_flags.csv failed");
  sum.frames = o.frames;
  sum.observed_surface_points = observed.size();
  {
    std::vector<std::pair<uint64_t, Eigen::Vector3f>> sorted(observed.begin(), observed.end());
    observed.clear();
    std::sort(sorted.begin(), sorted.end(),
              [](const auto& a, const auto& b) { return a.first < b.first; });
    PointCloud surface;
    surface.xyz_m.reserve(sorted.size());
    for (const auto& [key, p] : sorted) surface.xyz_m.push_back(p);
    HAZMAP_RETURN_IF_ERROR(
        ingest::WritePcdBinary(out / kTruthDir / "observed_surface.pcd", surface));
  }

  // Camera images, label masks and their truth.
  json calib_camera;
  if (o.camera) {
    const CameraModel& cam = o.camera_model;
    std::vector<double> stamps;
    for (double t = t_first + cam.offset_s; t < t_end; t += 1.0 / cam.rate_hz) stamps.push_back(t);
    std::string stamps_csv = "index,stamp\n";
    char line[64];
    for (size_t j = 0; j < stamps.size(); ++j) {
      std::snprintf(line, sizeof line, "%zu,%.6f\n", j, stamps[j]);
      stamps_csv += line;
    }
    HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(out / "camera/stamps.csv", stamps_csv));
    const size_t ibatch = size_t(threads);
    for (size_t j0 = 0; j0 < stamps.size(); j0 += ibatch) {
      if (interrupter.cancelled()) return Cancelled("simulation cancelled");
      const size_t j1 = std::min(stamps.size(), j0 + ibatch);
      std::vector<Status> status(j1 - j0);
      arena.execute([&] {
        tbb::parallel_for(j0, j1, [&](size_t j) {
          const Eigen::Isometry3d T = walk.PoseAt(stamps[j]) * cam.T_lidar_camera;
          CameraImage img = RenderImage(scene, cam, T, o.segmenter, j, o.seed);
          for (size_t px = 0; px < img.rgb.size(); px += 3) std::swap(img.rgb[px], img.rgb[px + 2]);
          using ingest::PngPixels;
          const int w = cam.width, h = cam.height;
          Status s = ingest::WritePng(out / ingest::NumberedPath("camera", j, ".png"), w, h,
                                      PngPixels::kBgr8, img.rgb.data());
          if (s.ok())
            s = ingest::WritePng(out / ingest::NumberedPath("labels", j, ".png"), w, h,
                                 PngPixels::kGray16, img.mask.data());
          if (s.ok())
            s = ingest::WritePng(out / ingest::NumberedPath("labels", j, "_conf.png"), w, h,
                                 PngPixels::kGray8, img.confidence.data());
          if (s.ok())
            s = ingest::WritePng(out / ingest::NumberedPath("truth/labels", j, ".png"), w, h,
                                 PngPixels::kGray16, img.class_id.data());
          status[j - j0] = s;
        });
      });
      for (const Status& s : status) HAZMAP_RETURN_IF_ERROR(s);
      interrupter.progress(0.95 * ((1.0 - image_share) + image_share * j1 / stamps.size()),
                           "image " + std::to_string(j1) + "/" + std::to_string(stamps.size()));
    }
    sum.images = uint32_t(stamps.size());
    calib_camera = {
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
    HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(out / "classes.json", classes.dump(2) + "\n"));
  }

  interrupter.progress(0.96, "imu and gas");
  if (o.imu) {
    std::string csv = "stamp,ax,ay,az,gx,gy,gz\n";
    char line[256];
    for (const ImuSample& s : SimulateImu(walk, o.imu_model, o.seed)) {
      if (s.stamp_s < t_first - lead_s || s.stamp_s > t_end) continue;
      std::snprintf(line, sizeof line, "%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f\n", s.stamp_s,
                    s.accel_mps2.x(), s.accel_mps2.y(), s.accel_mps2.z(), s.gyro_rad_s.x(),
                    s.gyro_rad_s.y(), s.gyro_rad_s.z());
      csv += line;
      ++sum.imu_samples;
    }
    HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(out / "imu.csv", csv));
  }
  GasField gas;
  if (o.gas) {
    gas = PlaceGasSources(scene, walk, o.gas_sources, o.seed);
    Rng rng = Rng::For(o.seed, 10);
    std::vector<LaggedSensor> sensors;
    for (const auto& [name, level] : gas.background_ppm) sensors.emplace_back(o.gas_t90_s, level);
    std::string csv = "stamp";
    for (const auto& [name, level] : gas.background_ppm) csv += "," + name + "_ppm";
    csv += ",temperature_C,humidity_pct\n";
    const double dt = Walk::kSamplePeriod_s;
    double next_reading = t_first - lead_s;
    char cell[64];
    for (double t = walk.start_s(); t <= t_end; t += dt) {
      const Eigen::Isometry3d T = walk.PoseAt(t);
      const Vector3d inlet = T * o.gas_inlet_lidar_m;
      for (size_t s = 0; s < sensors.size(); ++s)
        sensors[s].Step(gas.Concentration(scene, gas.background_ppm[s].first, inlet, t), dt);
      if (t + 1e-9 < next_reading) continue;
      std::snprintf(cell, sizeof cell, "%.3f", t);
      csv += cell;
      for (LaggedSensor& s : sensors) {
        const double y =
            std::max(0.0, s.value() + rng.Normal() * (o.gas_noise_ppm + 0.02 * s.value()));
        std::snprintf(cell, sizeof cell, ",%.3f", y);
        csv += cell;
      }
      std::snprintf(cell, sizeof cell, ",%.2f,%.1f\n", 19.0 + 0.5 * rng.Normal(),
                    55.0 + 2.0 * rng.Normal());
      csv += cell;
      ++sum.gas_readings;
      next_reading += 1.0;
    }
    HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(out / "gas.csv", csv));
    HAZMAP_RETURN_IF_ERROR(
        storage::WriteFileAtomic(out / kTruthDir / "gas.json", GasFieldJson(gas)));
  }

  // Trajectories, calibration, truth, and session.json last (it hashes every file).
  HAZMAP_RETURN_IF_ERROR(
      ingest::WriteTumTrajectory(out / "trajectory.txt", DriftedTrajectory(truth_traj, o)));
  HAZMAP_RETURN_IF_ERROR(
      ingest::WriteTumTrajectory(out / kTruthDir / "trajectory.txt", truth_traj));
  Eigen::Isometry3d T_lidar_imu = Eigen::Isometry3d::Identity();
  T_lidar_imu.translation() = o.imu_model.t_lidar_imu_m;
  json calib = {{"lidar",
                 {{"model", "Livox MID-360 (simulated)"},
                  {"fov_deg",
                   {{"horizontal", 360},
                    {"vertical_min", o.lidar.elevation_min_deg},
                    {"vertical_max", o.lidar.elevation_max_deg}}},
                  {"range_m", {{"min", o.lidar.min_range_m}, {"max", o.lidar.max_range_m}}},
                  {"frame_period_s", o.lidar.frame_period_s}}},
                {"T_lidar_imu", ingest::RowMajor16(T_lidar_imu)}};
  if (o.camera) {
    calib["camera"] = calib_camera;
    calib["T_lidar_camera"] = ingest::RowMajor16(o.camera_model.T_lidar_camera);
  }
  if (o.gas)
    calib["gas"] = {{"inlet_position_m",
                     {o.gas_inlet_lidar_m.x(), o.gas_inlet_lidar_m.y(), o.gas_inlet_lidar_m.z()}},
                    {"t90_s", o.gas_t90_s},
                    {"rate_hz", 1.0}};
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(out / "calibration.json", calib.dump(2) + "\n"));
  HAZMAP_RETURN_IF_ERROR(WriteSceneJson(out / kTruthDir / "scene.json", scene));
  const json sim = {{"format", "hazmap-sim-truth/1"},
                    {"preset", o.preset},
                    {"seed", o.seed},
                    {"frames", o.frames},
                    {"walk_length_m", sum.walk_length_m},
                    {"observed_surface_voxel_m", o.observed_surface_voxel_m},
                    {"lidar",
                     {{"points_per_frame", o.lidar.points_per_frame},
                      {"min_range_m", o.lidar.min_range_m},
                      {"max_range_m", o.lidar.max_range_m},
                      {"elevation_min_deg", o.lidar.elevation_min_deg},
                      {"elevation_max_deg", o.lidar.elevation_max_deg},
                      {"range_noise_m", o.lidar.range_noise_m},
                      {"outlier_share", o.lidar.outlier_share}}},
                    {"trajectory_error",
                     {{"drift_per_m", o.drift_per_m},
                      {"yaw_drift_rad_per_m", o.yaw_drift_rad_per_m},
                      {"jitter_m", o.jitter_m},
                      {"jitter_rad", o.jitter_rad}}}};
  HAZMAP_RETURN_IF_ERROR(
      storage::WriteFileAtomic(out / kTruthDir / "simulation.json", sim.dump(2) + "\n"));

  ingest::SessionManifest m;
  m.ship = "sim-" + o.preset + "-" + std::to_string(o.seed);
  m.session = "walk-" + std::to_string(o.seed);
  m.rig = "hazmap simulated rig (MID-360 lidar, RGB camera, IMU, gas sensor)";
  m.started = ingest::Iso8601Utc(t_first);
  if (o.gas) {
    for (const auto& [name, level] : gas.background_ppm) m.gas_columns[name + "_ppm"] = "ppm";
    m.gas_columns["temperature_C"] = "degC";
    m.gas_columns["humidity_pct"] = "%";
  }
  interrupter.progress(0.97, "hashing files for session.json");
  HAZMAP_RETURN_IF_ERROR(ingest::WriteSessionJson(out, m));
  // The ship's documents come from elsewhere than the rig: not part of the session.
  Truth truth;
  truth.preset = o.preset;
  truth.seed = o.seed;
  truth.scene = scene;
  truth.has_gas = o.gas;
  truth.gas = gas;
  HAZMAP_RETURN_IF_ERROR(WriteSampleIhm(truth, out));
  interrupter.progress(1.0, "done");
  return sum;
}

}  // namespace hazmap::sim
