// Importers of real recordings into session format v1 (see importers.h).
#include <algorithm>
#include <cmath>
#include <cstring>
#include <ctime>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <sstream>

#include "ingest/import_util.h"
#include "ingest/importers.h"
#include "ingest/pcd.h"
#include "ingest/png.h"
#include "ingest/session.h"
#include "storage/files.h"

namespace hazmap::ingest {
namespace {

namespace fs = std::filesystem;
using detail::PrepareOut;
using nlohmann::json;

std::string FrameName(size_t i) { return NumberedPath("lidar", i, ".pcd"); }

Result<std::vector<double>> ReadNumbers(const fs::path& path, size_t expected, int line_no,
                                        const std::string& line) {
  std::vector<double> v;
  std::istringstream ss(line);
  for (std::string tok; ss >> tok;) {
    try {
      v.push_back(std::stod(tok));
    } catch (const std::exception&) {
      return InvalidArgument(path.filename().string() + " line " + std::to_string(line_no) + ": '" +
                             tok + "' is not a number");
    }
  }
  if (expected && v.size() != expected)
    return InvalidArgument(path.filename().string() + " line " + std::to_string(line_no) +
                           ": expected " + std::to_string(expected) + " numbers, got " +
                           std::to_string(v.size()));
  return v;
}

std::vector<fs::path> Sorted(const fs::path& dir, const std::vector<std::string>& extensions) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_regular_file() && std::find(extensions.begin(), extensions.end(),
                                         e.path().extension().string()) != extensions.end())
      out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

PointCloud Finite(PointCloud c) {
  PointCloud out;
  for (size_t i = 0; i < c.size(); ++i) {
    if (!c.xyz_m[i].allFinite()) continue;
    out.xyz_m.push_back(c.xyz_m[i]);
    if (c.has_intensity()) out.intensity.push_back(c.intensity[i]);
    if (c.has_time()) out.t_s.push_back(c.t_s[i]);
  }
  return out;
}

Result<PointCloud> ReadBin(const fs::path& path, int floats_per_point, bool with_intensity) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(path.string() + ": cannot open");
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t stride = 4 * size_t(floats_per_point);
  if (bytes.size() % stride != 0)
    return InvalidArgument(path.filename().string() + ": " + std::to_string(bytes.size()) +
                           " bytes is not a whole number of " + std::to_string(stride) +
                           "-byte points");
  PointCloud c;
  const size_t n = bytes.size() / stride;
  for (size_t i = 0; i < n; ++i) {
    float v[4] = {0, 0, 0, 0};
    std::memcpy(v, bytes.data() + i * stride, stride);
    if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2])) continue;
    c.xyz_m.emplace_back(v[0], v[1], v[2]);
    if (with_intensity) c.intensity.push_back(v[3]);
  }
  return c;
}

Status Finish(const fs::path& out_dir, const std::vector<StampedPose>& trajectory,
              const json& calibration, SessionManifest manifest) {
  HAZMAP_RETURN_IF_ERROR(WriteTumTrajectory(out_dir / "trajectory.txt", trajectory));
  HAZMAP_RETURN_IF_ERROR(
      storage::WriteFileAtomic(out_dir / "calibration.json", calibration.dump(2) + "\n"));
  return WriteSessionJson(out_dir, manifest);
}

Status WriteStamps(const fs::path& out_dir, const std::vector<double>& stamps) {
  std::string csv = "index,stamp\n";
  char line[64];
  for (size_t i = 0; i < stamps.size(); ++i) {
    std::snprintf(line, sizeof line, "%zu,%.6f\n", i, stamps[i]);
    csv += line;
  }
  return storage::WriteFileAtomic(out_dir / "camera/stamps.csv", csv);
}

json CameraJson(double w, double h, double fx, double fy, double cx, double cy) {
  return {{"width", w},
          {"height", h},
          {"fx", fx},
          {"fy", fy},
          {"cx", cx},
          {"cy", cy},
          {"distortion", {{"model", "none"}, {"coeffs", json::array()}}}};
}

json DepthCameraLidar(const std::string& model, double w, double h, double fx, double fy) {
  const double deg = 180.0 / M_PI;
  return {{"model", model},
          {"fov_deg",
           {{"horizontal", 2 * std::atan(0.5 * w / fx) * deg},
            {"vertical_min", -std::atan(0.5 * h / fy) * deg},
            {"vertical_max", std::atan(0.5 * h / fy) * deg}}}};
}

}  // namespace

Status ImportGicpPair(const fs::path& dir, const fs::path& out_dir) {
  const fs::path rel = dir / "relative.txt";
  std::ifstream in(rel);
  if (!in) return NotFound(rel.string() + ": missing (fast_gicp relative pose)");
  std::vector<double> m;
  std::string line;
  for (int line_no = 1; std::getline(in, line); ++line_no) {
    HAZMAP_ASSIGN_OR_RETURN(std::vector<double> v, ReadNumbers(rel, 0, line_no, line));
    m.insert(m.end(), v.begin(), v.end());
  }
  if (m.size() != 16) return InvalidArgument(rel.filename().string() + ": expected a 4x4 matrix");
  const std::vector<fs::path> pcds = Sorted(dir, {".pcd"});
  if (pcds.size() != 2)
    return InvalidArgument(dir.string() + ": expected the two scans (target, source) as .pcd");
  Eigen::Matrix4d T;
  for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = m[i];
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));
  std::vector<StampedPose> traj(2);
  traj[0].stamp_s = 0.0;
  traj[1].stamp_s = 0.1;
  traj[1].T_world_lidar.matrix() = T;  // world = the target scan's frame
  for (int i = 0; i < 2; ++i) {
    HAZMAP_ASSIGN_OR_RETURN(PointCloud c, ReadPcd(pcds[i], pcds[i].filename().string()));
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(i), Finite(c)));
  }
  const json calib = {
      {"lidar",
       {{"model", "Velodyne HDL-32E class (fast_gicp test pair)"},
        {"fov_deg", {{"horizontal", 360}, {"vertical_min", -31}, {"vertical_max", 11}}}}}};
  SessionManifest manifest;
  manifest.ship = "gicp-pair";
  manifest.session = pcds[0].stem().string() + "-" + pcds[1].stem().string();
  manifest.rig = "fast_gicp data (koide3)";
  manifest.started = Iso8601Utc(0);
  return Finish(out_dir, traj, calib, manifest);
}

Status ImportPcdFrames(const std::vector<fs::path>& files, const fs::path& out_dir,
                       const PcdFramesOptions& o) {
  if (files.empty()) return InvalidArgument("no PCD files given");
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));
  const std::regex stamp_re(R"(frame_(\d{4})(\d{2})(\d{2})T(\d{2})(\d{2})(\d{2})(\.\d+)\.pcd)");
  std::vector<StampedPose> traj;
  std::vector<double> image_stamps;
  int width = 0, height = 0;
  for (size_t i = 0; i < files.size(); ++i) {
    const std::string name = files[i].filename().string();
    HAZMAP_ASSIGN_OR_RETURN(PointCloud c, ReadPcd(files[i], name));
    StampedPose p;
    std::smatch m;
    if (std::regex_match(name, m, stamp_re)) {
      std::tm tm{};
      tm.tm_year = std::stoi(m[1]) - 1900;
      tm.tm_mon = std::stoi(m[2]) - 1;
      tm.tm_mday = std::stoi(m[3]);
      tm.tm_hour = std::stoi(m[4]);
      tm.tm_min = std::stoi(m[5]);
      tm.tm_sec = std::stoi(m[6]);
      p.stamp_s = double(timegm(&tm)) + std::stod(m[7]);
    } else {
      p.stamp_s = o.frame_period_s * double(i);
    }
    if (!traj.empty() && !(p.stamp_s > traj.back().stamp_s))
      return InvalidArgument(name +
                             ": its time is not after the previous file's; give the files "
                             "in recording order");
    traj.push_back(p);
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(i), Finite(c)));
    Result<PcdColors> colors = ReadPcdColors(files[i], name);
    if (colors.ok() && colors->height > 1) {  // an organized RGB-D cloud: keep its image
      std::vector<uint8_t> bgr(colors->rgb.size());
      for (size_t k = 0; k < bgr.size(); k += 3) {
        bgr[k] = colors->rgb[k + 2];
        bgr[k + 1] = colors->rgb[k + 1];
        bgr[k + 2] = colors->rgb[k];
      }
      width = int(colors->width);
      height = int(colors->height);
      std::error_code ec;
      fs::create_directories(out_dir / "camera", ec);
      HAZMAP_RETURN_IF_ERROR(WritePng(out_dir / NumberedPath("camera", image_stamps.size(), ".png"),
                                      width, height, PngPixels::kBgr8, bgr.data()));
      image_stamps.push_back(p.stamp_s);
    }
  }
  json calib = {{"lidar", DepthCameraLidar("RGB-D camera (PCD frames)", 640, 480, o.fx, o.fy)}};
  if (!image_stamps.empty()) {
    if (image_stamps.size() != files.size())
      return InvalidArgument("some PCD files have colours and some not; import them separately");
    HAZMAP_RETURN_IF_ERROR(WriteStamps(out_dir, image_stamps));
    calib["camera"] = CameraJson(width, height, o.fx, o.fy, o.cx, o.cy);
    calib["T_lidar_camera"] =
        RowMajor16(Eigen::Isometry3d::Identity());  // the cloud is in its frame
    calib["lidar"] = DepthCameraLidar("RGB-D camera (PCD frames)", width, height, o.fx, o.fy);
  }
  SessionManifest manifest;
  manifest.ship = "pcd-frames";
  manifest.session = files.front().stem().string();
  manifest.rig = "static sensor, PCD frames";
  manifest.started = Iso8601Utc(traj.front().stamp_s);
  return Finish(out_dir, traj, calib, manifest);
}

Status ImportRgbdSequence(const fs::path& dir, const fs::path& out_dir, const RgbdOptions& o,
                          const Interrupter& interrupter) {
  const std::vector<fs::path> images = Sorted(dir / "image", {".jpg", ".png"});
  const std::vector<fs::path> depths = Sorted(dir / "depth", {".png"});
  const fs::path log = dir / "scene/key.log";
  std::ifstream in(log);
  if (!in) return NotFound(log.string() + ": missing (camera-to-world trajectory)");
  std::vector<Eigen::Matrix4d> poses;
  std::string line;
  for (int line_no = 1; std::getline(in, line); ++line_no) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    Result<std::vector<double>> head = ReadNumbers(log, 3, line_no, line);
    if (!head.ok()) return head.status();
    Eigen::Matrix4d T;
    for (int r = 0; r < 4; ++r) {
      if (!std::getline(in, line))
        return InvalidArgument("scene/key.log: the matrix after line " + std::to_string(line_no) +
                               " is incomplete");
      HAZMAP_ASSIGN_OR_RETURN(std::vector<double> row, ReadNumbers(log, 4, line_no + r + 1, line));
      for (int c = 0; c < 4; ++c) T(r, c) = row[c];
    }
    line_no += 4;
    poses.push_back(T);
  }
  if (depths.empty() || depths.size() != poses.size() || images.size() != poses.size())
    return InvalidArgument(dir.string() + ": " + std::to_string(images.size()) + " images, " +
                           std::to_string(depths.size()) + " depth maps and " +
                           std::to_string(poses.size()) + " poses; they must pair up one to one");
  auto stamp_of = [](const fs::path& p) -> Result<double> {
    const std::string s = p.stem().string();
    const size_t dash = s.find('-');
    if (dash == std::string::npos)
      return InvalidArgument(p.filename().string() + ": expected <frame>-<microseconds>");
    return std::stod(s.substr(dash + 1)) * 1e-6;
  };
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));
  std::error_code ec;
  fs::create_directories(out_dir / "camera", ec);
  std::vector<StampedPose> traj;
  std::vector<double> image_stamps;
  int width = 0, height = 0;
  for (size_t i = 0; i < poses.size(); ++i) {
    if (interrupter.cancelled()) return Cancelled("import cancelled");
    const cv::Mat depth = cv::imread(depths[i].string(), cv::IMREAD_UNCHANGED);
    if (depth.empty() || depth.type() != CV_16UC1)
      return InvalidArgument("depth/" + depths[i].filename().string() +
                             ": not a 16-bit single-channel PNG");
    width = depth.cols;
    height = depth.rows;
    PointCloud cloud;
    for (int v = 0; v < depth.rows; v += o.stride_px)
      for (int u = 0; u < depth.cols; u += o.stride_px) {
        const double z = depth.at<uint16_t>(v, u) * o.depth_scale_m;
        if (z <= 0 || z > o.max_depth_m) continue;
        cloud.xyz_m.emplace_back(float((u - o.cx) * z / o.fx), float((v - o.cy) * z / o.fy),
                                 float(z));
      }
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(i), cloud));
    HAZMAP_ASSIGN_OR_RETURN(const double depth_stamp_s, stamp_of(depths[i]));
    HAZMAP_ASSIGN_OR_RETURN(const double image_stamp_s, stamp_of(images[i]));
    StampedPose p;
    p.stamp_s = depth_stamp_s;
    p.T_world_lidar.matrix() = poses[i];
    p.T_world_lidar.linear() =
        Eigen::Quaterniond(poses[i].topLeftCorner<3, 3>()).normalized().toRotationMatrix();
    traj.push_back(p);
    image_stamps.push_back(image_stamp_s);
    fs::copy_file(images[i],
                  out_dir / NumberedPath("camera", i, images[i].extension().string().c_str()), ec);
    if (ec) return Internal("copy " + images[i].string() + ": " + ec.message());
    interrupter.progress(double(i + 1) / poses.size(), depths[i].filename().string());
  }
  json calib = {{"lidar", DepthCameraLidar("PrimeSense-class depth camera (fountain_rgbd)", width,
                                           height, o.fx, o.fy)},
                {"camera", CameraJson(width, height, o.fx, o.fy, o.cx, o.cy)},
                {"T_lidar_camera", RowMajor16(Eigen::Isometry3d::Identity())}};
  HAZMAP_RETURN_IF_ERROR(WriteStamps(out_dir, image_stamps));
  SessionManifest manifest;
  manifest.ship = "fountain-rgbd";
  manifest.session = dir.filename().string();
  manifest.rig = "RGB-D camera (Zhou & Koltun 2014 fountain sequence)";
  manifest.started = Iso8601Utc(traj.front().stamp_s);
  return Finish(out_dir, traj, calib, manifest);
}

Status ImportDronePilotGas(const fs::path& csv, const fs::path& out_dir) {
  std::ifstream in(csv);
  if (!in) return NotFound(csv.string() + ": cannot open");
  std::string line;
  std::getline(in, line);
  if (line.rfind("Time,X,Y,Z,Gas1L,Gas1R", 0) != 0)
    return InvalidArgument(csv.filename().string() +
                           " line 1: expected the header Time,X,Y,Z,Gas1L,Gas1R");
  struct Row {
    double t, x, y, z, left, right;
  };
  std::vector<Row> rows;
  for (int line_no = 2; std::getline(in, line); ++line_no) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    HAZMAP_ASSIGN_OR_RETURN(std::vector<double> v, ReadNumbers(csv, 6, line_no, line));
    Row r{v[0] * 1e-3, v[1], v[2], v[3], v[4], v[5]};
    if (!rows.empty() && !(r.t > rows.back().t))
      return InvalidArgument(csv.filename().string() + " line " + std::to_string(line_no) +
                             ": Time does not increase");
    rows.push_back(r);
  }
  if (rows.size() < 2) return InvalidArgument(csv.filename().string() + ": fewer than two rows");
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));
  std::vector<StampedPose> traj;
  for (size_t i = 0; i < rows.size(); ++i) {
    StampedPose p;
    p.stamp_s = rows[i].t;
    p.T_world_lidar.translation() = Eigen::Vector3d(rows[i].x, rows[i].y, rows[i].z);
    traj.push_back(p);
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(i), PointCloud{}));
  }
  std::string gas = "stamp,sgp30_left_raw,sgp30_right_raw\n";
  char buf[96];
  size_t k = 0;
  for (double t = rows.front().t; t <= rows.back().t + 1e-9; t += 1.0) {
    while (k + 1 < rows.size() && rows[k + 1].t <= t + 1e-9) ++k;
    std::snprintf(buf, sizeof buf, "%.3f,%.0f,%.0f\n", t, rows[k].left, rows[k].right);
    gas += buf;
  }
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(out_dir / "gas.csv", gas));
  const json calib = {{"lidar", {{"model", "none: Crazyflie with an SGP30 gas deck (no lidar)"}}},
                      {"gas", {{"inlet_position_m", {0, 0, 0}}, {"rate_hz", 1.0}}}};
  SessionManifest manifest;
  manifest.ship = "dronepilot-gas";
  manifest.session = csv.stem().string();
  manifest.rig = "Crazyflie nano-drone, two SGP30 MOX sensors (DronePilot)";
  manifest.started = Iso8601Utc(0);
  manifest.gas_columns = {{"sgp30_left_raw", "raw (uncalibrated; lower means more gas)"},
                          {"sgp30_right_raw", "raw (uncalibrated; lower means more gas)"}};
  return Finish(out_dir, traj, calib, manifest);
}

Status ImportGlimDump(const fs::path& dir, const fs::path& out_dir, const Interrupter& intr) {
  std::ifstream in(dir / "traj_lidar.txt");
  if (!in) return NotFound((dir / "traj_lidar.txt").string() + ": missing (GLIM trajectory)");
  std::stringstream ss;
  ss << in.rdbuf();
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> traj,
                          ParseTumTrajectory(ss.str(), "traj_lidar.txt"));
  const fs::path frames_dir = fs::is_directory(dir / "frames") ? dir / "frames" : dir;
  const std::vector<fs::path> frames = Sorted(frames_dir, {".pcd", ".bin"});
  if (frames.size() != traj.size())
    return InvalidArgument(frames_dir.string() + ": " + std::to_string(frames.size()) +
                           " clouds for " + std::to_string(traj.size()) +
                           " poses in traj_lidar.txt; there must be one per pose");
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));
  for (size_t i = 0; i < frames.size(); ++i) {
    if (intr.cancelled()) return Cancelled("import cancelled");
    HAZMAP_ASSIGN_OR_RETURN(PointCloud c, frames[i].extension() == ".bin"
                                              ? ReadBin(frames[i], 3, false)
                                              : ReadPcd(frames[i], frames[i].filename().string()));
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(i), Finite(c)));
    intr.progress(double(i + 1) / frames.size(), frames[i].filename().string());
  }
  const json calib = {{"lidar", {{"model", "unknown (GLIM dump)"}}}};
  SessionManifest manifest;
  manifest.ship = "glim-dump";
  manifest.session = dir.filename().string();
  manifest.rig = "GLIM";
  manifest.started = Iso8601Utc(traj.front().stamp_s);
  return Finish(out_dir, traj, calib, manifest);
}

Status ImportKitti(const fs::path& seq, const fs::path& poses_file, const fs::path& out_dir,
                   const Interrupter& intr) {
  // Tr: velodyne -> camera 0.
  Eigen::Matrix4d Tr = Eigen::Matrix4d::Identity();
  {
    std::ifstream in(seq / "calib.txt");
    if (!in) return NotFound((seq / "calib.txt").string() + ": missing (KITTI calibration)");
    std::string line;
    bool found = false;
    for (int line_no = 1; std::getline(in, line); ++line_no) {
      if (line.rfind("Tr:", 0) != 0) continue;
      HAZMAP_ASSIGN_OR_RETURN(std::vector<double> v,
                              ReadNumbers(seq / "calib.txt", 12, line_no, line.substr(3)));
      for (int i = 0; i < 12; ++i) Tr(i / 4, i % 4) = v[i];
      found = true;
    }
    if (!found) return InvalidArgument("calib.txt: no 'Tr:' line (velodyne to camera)");
  }
  std::vector<double> times;
  {
    std::ifstream in(seq / "times.txt");
    if (!in) return NotFound((seq / "times.txt").string() + ": missing");
    std::string line;
    for (int line_no = 1; std::getline(in, line); ++line_no) {
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      HAZMAP_ASSIGN_OR_RETURN(std::vector<double> v,
                              ReadNumbers(seq / "times.txt", 1, line_no, line));
      times.push_back(v[0]);
    }
  }
  std::vector<StampedPose> traj;
  {
    std::ifstream in(poses_file);
    if (!in) return NotFound(poses_file.string() + ": missing (KITTI poses)");
    std::string line;
    for (int line_no = 1; std::getline(in, line); ++line_no) {
      if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
      HAZMAP_ASSIGN_OR_RETURN(std::vector<double> v, ReadNumbers(poses_file, 12, line_no, line));
      Eigen::Matrix4d P = Eigen::Matrix4d::Identity();
      for (int i = 0; i < 12; ++i) P(i / 4, i % 4) = v[i];
      if (traj.size() >= times.size())
        return InvalidArgument(poses_file.filename().string() + " has more poses than times.txt");
      StampedPose p;
      p.stamp_s = times[traj.size()];
      const Eigen::Matrix4d W = Tr.inverse() * P * Tr;  // world = the first velodyne frame
      p.T_world_lidar.matrix() = W;
      p.T_world_lidar.linear() =
          Eigen::Quaterniond(W.topLeftCorner<3, 3>()).normalized().toRotationMatrix();
      traj.push_back(p);
    }
  }
  const std::vector<fs::path> scans = Sorted(seq / "velodyne", {".bin"});
  if (scans.size() != traj.size())
    return InvalidArgument((seq / "velodyne").string() + ": " + std::to_string(scans.size()) +
                           " scans for " + std::to_string(traj.size()) + " poses");
  HAZMAP_RETURN_IF_ERROR(PrepareOut(out_dir));
  for (size_t i = 0; i < scans.size(); ++i) {
    if (intr.cancelled()) return Cancelled("import cancelled");
    HAZMAP_ASSIGN_OR_RETURN(PointCloud c, ReadBin(scans[i], 4, true));
    HAZMAP_RETURN_IF_ERROR(WritePcdBinary(out_dir / FrameName(i), c));
    intr.progress(double(i + 1) / scans.size(), scans[i].filename().string());
  }
  const json calib = {
      {"lidar",
       {{"model", "Velodyne HDL-64E (KITTI)"},
        {"fov_deg", {{"horizontal", 360}, {"vertical_min", -24.9}, {"vertical_max", 2.0}}}}}};
  SessionManifest manifest;
  manifest.ship = "kitti";
  manifest.session = seq.filename().string();
  manifest.rig = "KITTI odometry";
  manifest.started = Iso8601Utc(0);
  return Finish(out_dir, traj, calib, manifest);
}

}  // namespace hazmap::ingest
