#include "ingest/importers.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <regex>
#include <sstream>
#include <vector>

#include "ingest/import_util.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "storage/files.h"

namespace hazmap::ingest {
namespace {

namespace fs = std::filesystem;

using detail::PrepareOut;

std::string FrameName(size_t i) { return NumberedPath("lidar", i, ".pcd"); }

}  // namespace

Status ImportBalm(const fs::path& balm_dir, const fs::path& out_dir,
                  const Interrupter& interrupter) {
  const fs::path csv = balm_dir / "alidarPose.csv";
  std::ifstream in(csv);
  if (!in) return NotFound(csv.string() + ": missing (BALM pose file)");
  std::vector<StampedPose> poses;
  std::vector<double> block;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.find_first_not_of(" \t\r,") == std::string::npos) continue;
    std::stringstream ss(line);
    for (std::string tok; std::getline(ss, tok, ',');) {
      if (tok.find_first_not_of(" \t\r") == std::string::npos) continue;
      try {
        block.push_back(std::stod(tok));
      } catch (const std::exception&) {
        return InvalidArgument(csv.filename().string() + " line " + std::to_string(line_no) +
                               ": '" + tok + "' is not a number");
      }
    }
    if (block.size() % 4 != 0) {
      return InvalidArgument(csv.filename().string() + " line " + std::to_string(line_no) +
                             ": expected 4 comma-separated values");
    }
    if (block.size() == 16) {
      Eigen::Matrix3d r;
      r << block[0], block[1], block[2], block[4], block[5], block[6], block[8], block[9],
          block[10];
      // The file rounds to 6 decimals; project back onto SO(3).
      Eigen::JacobiSVD<Eigen::Matrix3d> svd(r, Eigen::ComputeFullU | Eigen::ComputeFullV);
      Eigen::Matrix3d rot = svd.matrixU() * svd.matrixV().transpose();
      StampedPose p;
      p.stamp_s = block[15];
      p.T_world_lidar =
          Eigen::Translation3d(block[3], block[7], block[11]) * Eigen::Quaterniond(rot);
      poses.push_back(p);
      block.clear();
    }
  }
  if (!block.empty())
    return InvalidArgument(csv.filename().string() + ": last pose block is incomplete");

  std::vector<std::pair<size_t, fs::path>> frames;
  const std::regex name_re("full([0-9]+)\\.pcd");
  for (const auto& entry : fs::directory_iterator(balm_dir)) {
    std::smatch m;
    const std::string fname = entry.path().filename().string();
    if (std::regex_match(fname, m, name_re)) frames.emplace_back(std::stoul(m[1]), entry.path());
  }
  std::sort(frames.begin(), frames.end());
  if (frames.empty()) return NotFound(balm_dir.string() + ": no fullN.pcd frames");
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));

  std::vector<StampedPose> trajectory;
  for (size_t i = 0; i < frames.size(); ++i) {
    if (interrupter.cancelled()) return Cancelled("import cancelled");
    const auto& [k, path] = frames[i];
    if (k >= poses.size()) {
      return InvalidArgument(path.filename().string() + ": no pose block " + std::to_string(k) +
                             " in alidarPose.csv (" + std::to_string(poses.size()) + " poses)");
    }
    HAZMAP_ASSIGN_OR_RETURN(PointCloud cloud, ReadPcd(path, path.filename().string()));
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(i), cloud));
    trajectory.push_back(poses[k]);
    interrupter.progress(double(i + 1) / double(frames.size()), path.filename().string());
  }
  HAZMAP_RETURN_IF_ERROR(WriteTumTrajectory(out_dir / "trajectory.txt", trajectory));
  const nlohmann::json calib = {
      {"lidar",
       {{"model", "Ouster OS0-64 class (BALM benchmark_realworld)"},
        {"fov_deg", {{"horizontal", 360}, {"vertical_min", -45}, {"vertical_max", 45}}}}}};
  HAZMAP_RETURN_IF_ERROR(
      storage::WriteFileAtomic(out_dir / "calibration.json", calib.dump(2) + "\n"));
  SessionManifest manifest;
  manifest.ship = "balm-realworld";
  manifest.session = "benchmark_realworld-" + std::to_string(frames.front().first) + "-" +
                     std::to_string(frames.back().first);
  manifest.rig = "BALM 2.0 benchmark (hku-mars)";
  manifest.started = "2021-09-02T10:15:58Z";
  return WriteSessionJson(out_dir, manifest);
}

Status WriteSampleSession(const fs::path& out_dir, const SampleSessionOptions& o) {
  if (o.frames == 0 || o.rings < 2 || o.azimuth_steps < 4) {
    return InvalidArgument("sample session needs frames >= 1, rings >= 2, azimuth_steps >= 4");
  }
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));
  const Eigen::Vector3d room_min(0, 0, 0), room_max(8, 5, 3);
  const Eigen::Vector3d pillar_min(5, 2, 0), pillar_max(6, 3, 3);
  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> noise(0.0, o.range_noise_m);
  const double kPi = 3.14159265358979323846;

  // Distance along a unit ray from `origin` to the first surface hit.
  auto cast = [&](const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, float& intensity) {
    double best = 1e9;
    for (int a = 0; a < 3; ++a) {  // room walls, seen from inside
      if (std::abs(dir[a]) < 1e-12) continue;
      const double t = ((dir[a] > 0 ? room_max[a] : room_min[a]) - origin[a]) / dir[a];
      if (t > 0 && t < best) best = t, intensity = a == 2 ? 20.f : 60.f;
    }
    double t0 = 0, t1 = 1e9;  // pillar (slab test)
    for (int a = 0; a < 3; ++a) {
      if (std::abs(dir[a]) < 1e-12) {
        if (origin[a] < pillar_min[a] || origin[a] > pillar_max[a]) return best;
        continue;
      }
      double ta = (pillar_min[a] - origin[a]) / dir[a], tb = (pillar_max[a] - origin[a]) / dir[a];
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta);
      t1 = std::min(t1, tb);
    }
    if (t0 <= t1 && t0 > 0 && t0 < best) best = t0, intensity = 120.f;
    return best;
  };

  std::vector<StampedPose> trajectory;
  for (uint32_t f = 0; f < o.frames; ++f) {
    const double s = o.frames == 1 ? 0.0 : double(f) / (o.frames - 1);
    StampedPose pose;
    pose.stamp_s = 1700000000.0 + 0.1 * f;
    const double yaw = 0.3 * s;
    pose.T_world_lidar = Eigen::Translation3d(1.5 + 2.5 * s, 1.2 + 0.6 * s, 1.4) *
                         Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ());
    const Eigen::Vector3d origin = pose.T_world_lidar.translation();
    PointCloud cloud;
    for (uint32_t r = 0; r < o.rings; ++r) {
      const double elev = (-7.0 + 59.0 * r / (o.rings - 1)) * kPi / 180.0;
      for (uint32_t k = 0; k < o.azimuth_steps; ++k) {
        const double az = 2 * kPi * (k + 0.5 * (r % 2)) / o.azimuth_steps;
        const Eigen::Vector3d dir_lidar(std::cos(elev) * std::cos(az),
                                        std::cos(elev) * std::sin(az), std::sin(elev));
        const Eigen::Vector3d dir_world = pose.T_world_lidar.rotation() * dir_lidar;
        float intensity = 0;
        const double range = cast(origin, dir_world, intensity) + noise(rng);
        if (range < 0.1 || range > 40) continue;
        cloud.xyz_m.push_back((dir_lidar * range).cast<float>());
        cloud.intensity.push_back(intensity);
      }
    }
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(f), cloud));
    trajectory.push_back(pose);
  }
  HAZMAP_RETURN_IF_ERROR(WriteTumTrajectory(out_dir / "trajectory.txt", trajectory));
  const nlohmann::json calib = {
      {"lidar",
       {{"model", "hand-made sample (MID-360 field of view)"},
        {"fov_deg", {{"horizontal", 360}, {"vertical_min", -7}, {"vertical_max", 52}}}}}};
  HAZMAP_RETURN_IF_ERROR(
      storage::WriteFileAtomic(out_dir / "calibration.json", calib.dump(2) + "\n"));
  SessionManifest manifest;
  manifest.ship = "sample-ship";
  manifest.session = "sample-room-seed" + std::to_string(o.seed);
  manifest.rig = "hazmap sample generator";
  manifest.started = "2023-11-14T22:13:20Z";
  return WriteSessionJson(out_dir, manifest);
}

}  // namespace hazmap::ingest
