#include "ingest/session.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <ctime>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "ingest/camera.h"
#include "ingest/gas.h"
#include "ingest/imu.h"
#include "ingest/pcd.h"
#include "ingest/sha256.h"
#include "storage/files.h"

namespace hazmap::ingest {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

Result<json> ParseJson(const std::string& text, const std::string& name) {
  try {
    return json::parse(text);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
    // e.what() carries "line L, column C".
    return InvalidArgument(name + ": invalid JSON: " + std::string(e.what()));
  }
}

bool IsFrameName(const std::string& file) {
  if (file.size() != 10 || file.substr(6) != ".pcd") return false;
  return std::all_of(file.begin(), file.begin() + 6, [](char c) { return c >= '0' && c <= '9'; });
}

}  // namespace

Result<std::string> ReadText(const fs::path& path, const std::string& name) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(name + ": missing (required by " + kSessionFormat + ")");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Status ValidateRelativePath(const std::string& path) {
  if (path.empty()) return InvalidArgument("empty file path");
  if (path.size() > 1024) return InvalidArgument("file path longer than 1024 bytes");
  if (path.front() == '/') return InvalidArgument("path '" + path + "' is absolute");
  if (path.find('\\') != std::string::npos || path.find('\0') != std::string::npos) {
    return InvalidArgument("path '" + path + "' contains a backslash or NUL");
  }
  std::stringstream ss(path);
  for (std::string part; std::getline(ss, part, '/');) {
    if (part.empty() || part == "." || part == "..") {
      return InvalidArgument("path '" + path +
                             "' escapes the session or has an empty, '.' or '..' component");
    }
    if (part.front() == '.') {
      return InvalidArgument("path '" + path + "' has a hidden component '" + part + "'");
    }
  }
  if (path.back() == '/') return InvalidArgument("path '" + path + "' names a directory");
  return Status::Ok();
}

Result<SessionManifest> ParseSessionJson(const std::string& text, const std::string& name) {
  HAZMAP_ASSIGN_OR_RETURN(json parsed, ParseJson(text, name));
  const json& j = parsed;
  if (!j.is_object()) return InvalidArgument(name + ": top level must be an object");
  if (!j.contains("format") || j["format"] != kSessionFormat) {
    return InvalidArgument(name + ": \"format\" must be \"" + kSessionFormat + "\"");
  }
  SessionManifest m;
  for (auto [key, target] : {std::pair{"ship", &m.ship}, std::pair{"session", &m.session},
                             std::pair{"rig", &m.rig}, std::pair{"started", &m.started}}) {
    if (!j.contains(key)) {
      if (std::string(key) == "ship" || std::string(key) == "session") {
        return InvalidArgument(name + ": missing \"" + key + "\"");
      }
      continue;
    }
    if (!j[key].is_string()) return InvalidArgument(name + ": \"" + key + "\" must be a string");
    *target = j[key].get<std::string>();
  }
  if (m.ship.empty() || m.session.empty()) {
    return InvalidArgument(name + ": \"ship\" and \"session\" must not be empty");
  }
  if (!j.contains("files") || !j["files"].is_object()) {
    return InvalidArgument(name + ": \"files\" must be an object of path -> sha256");
  }
  for (const auto& [path, sha] : j["files"].items()) {
    HAZMAP_RETURN_IF_ERROR(ValidateRelativePath(path));
    if (!sha.is_string() || !IsSha256Hex(sha.get<std::string>())) {
      return InvalidArgument(name + ": files[\"" + path + "\"] is not a lower-case hex sha256");
    }
    m.files[path] = sha.get<std::string>();
  }
  if (j.contains("gas_columns")) {
    if (!j["gas_columns"].is_object())
      return InvalidArgument(name + ": \"gas_columns\" must be an object of column -> unit");
    for (const auto& [column, unit] : j["gas_columns"].items()) {
      if (!unit.is_string())
        return InvalidArgument(name + ": gas_columns[\"" + column + "\"] must be a unit string");
      m.gas_columns[column] = unit.get<std::string>();
    }
  }
  return m;
}

Status ValidateCalibrationJson(const std::string& text, const std::string& name) {
  HAZMAP_ASSIGN_OR_RETURN(json parsed, ParseJson(text, name));
  const json& j = parsed;
  if (!j.is_object() || !j.contains("lidar") || !j["lidar"].is_object()) {
    return InvalidArgument(name + ": needs a \"lidar\" object");
  }
  if (j.contains("camera")) {
    const json& c = j["camera"];
    for (const char* k : {"width", "height", "fx", "fy", "cx", "cy"}) {
      if (!c.contains(k) || !c[k].is_number() || !(c[k].get<double>() > 0)) {
        return InvalidArgument(name + ": camera." + k + " must be a positive number");
      }
    }
  }
  for (const char* k : {"T_lidar_camera", "T_lidar_imu"}) {
    if (!j.contains(k)) continue;
    const json& t = j[k];
    if (!t.is_array() || t.size() != 16 ||
        !std::all_of(t.begin(), t.end(), [](const json& v) { return v.is_number(); })) {
      return InvalidArgument(name + ": " + k + " must be 16 numbers (4x4, row-major)");
    }
  }
  return Status::Ok();
}

Result<visibility::LidarFov> ReadLidarFov(const fs::path& session_dir) {
  const std::string name = "calibration.json";
  HAZMAP_ASSIGN_OR_RETURN(std::string text, ReadText(session_dir / name, name));
  return ParseLidarFov(text, name);
}

Result<std::vector<StampedPose>> ReadTumTrajectory(const fs::path& path) {
  const std::string name = path.filename().string();
  HAZMAP_ASSIGN_OR_RETURN(std::string text, ReadText(path, name));
  return ParseTumTrajectory(text, name);
}

Result<visibility::LidarFov> ParseLidarFov(const std::string& text, const std::string& name) {
  HAZMAP_RETURN_IF_ERROR(ValidateCalibrationJson(text, name));
  const json j = json::parse(text);
  const json& lidar = j["lidar"];
  visibility::LidarFov fov;
  auto number = [&](const json& obj, const char* key, double* out, const std::string& where) {
    if (!obj.contains(key)) return Status::Ok();
    if (!obj[key].is_number())
      return InvalidArgument(name + ": " + where + key + " must be a number");
    *out = obj[key].get<double>();
    return Status::Ok();
  };
  if (lidar.contains("fov_deg")) {
    const json& f = lidar["fov_deg"];
    if (!f.is_object()) return InvalidArgument(name + ": lidar.fov_deg must be an object");
    HAZMAP_RETURN_IF_ERROR(number(f, "vertical_min", &fov.elevation_min_deg, "lidar.fov_deg."));
    HAZMAP_RETURN_IF_ERROR(number(f, "vertical_max", &fov.elevation_max_deg, "lidar.fov_deg."));
    HAZMAP_RETURN_IF_ERROR(number(f, "horizontal", &fov.horizontal_deg, "lidar.fov_deg."));
  }
  if (lidar.contains("range_m")) {
    const json& r = lidar["range_m"];
    if (!r.is_object()) return InvalidArgument(name + ": lidar.range_m must be an object");
    HAZMAP_RETURN_IF_ERROR(number(r, "min", &fov.min_range_m, "lidar.range_m."));
    HAZMAP_RETURN_IF_ERROR(number(r, "max", &fov.max_range_m, "lidar.range_m."));
  }
  if (!(fov.elevation_min_deg < fov.elevation_max_deg) || fov.elevation_min_deg < -90 ||
      fov.elevation_max_deg > 90 || !(fov.horizontal_deg > 0 && fov.horizontal_deg <= 360))
    return InvalidArgument(name +
                           ": lidar.fov_deg needs -90 <= vertical_min < vertical_max <= 90 "
                           "and 0 < horizontal <= 360");
  if (!(fov.min_range_m >= 0 && fov.max_range_m > fov.min_range_m))
    return InvalidArgument(name + ": lidar.range_m needs 0 <= min < max");
  return fov;
}

Result<std::vector<StampedPose>> ParseTumTrajectory(const std::string& text,
                                                    const std::string& name) {
  std::vector<StampedPose> out;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream ls(line);
    std::vector<double> v;
    std::string tok;
    while (ls >> tok) {
      try {
        size_t used = 0;
        v.push_back(std::stod(tok, &used));
        if (used != tok.size()) throw std::invalid_argument(tok);
      } catch (const std::exception&) {
        return InvalidArgument(name + " line " + std::to_string(line_no) + ": '" + tok +
                               "' is not a number");
      }
    }
    const std::string at = name + " line " + std::to_string(line_no) + ": ";
    if (v.size() != 8) {
      return InvalidArgument(at + "expected 8 values (stamp x y z qx qy qz qw), got " +
                             std::to_string(v.size()));
    }
    if (!std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); })) {
      return InvalidArgument(at + "NaN or infinite value in pose");
    }
    if (!out.empty() && !(v[0] > out.back().stamp_s)) {
      return InvalidArgument(at + "stamp " + std::to_string(v[0]) +
                             " is not after the previous stamp " +
                             std::to_string(out.back().stamp_s) + " (stamps must increase)");
    }
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (std::abs(q.norm() - 1.0) > 1e-3) {
      return InvalidArgument(at + "quaternion norm is " + std::to_string(q.norm()) +
                             ", expected 1");
    }
    q.normalize();
    StampedPose pose;
    pose.stamp_s = v[0];
    pose.T_world_lidar = Eigen::Translation3d(v[1], v[2], v[3]) * q;
    out.push_back(pose);
  }
  if (out.empty()) return InvalidArgument(name + ": no poses");
  return out;
}

Result<SessionInfo> ValidateSessionDir(const fs::path& dir, const ValidateOptions& options) {
  SessionInfo info;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFound(dir.string() + " is not a directory");

  // Every regular file, relative path -> size; links refused.
  std::map<std::string, uint64_t> present;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (ec) return Internal("listing " + dir.string() + ": " + ec.message());
    const std::string rel = fs::relative(it->path(), dir).generic_string();
    if (it.depth() == 0 && IsBesideSession(rel) && it->is_directory()) {
      it.disable_recursion_pending();  // ground truth beside a simulated session
      continue;
    }
    if (it->is_symlink())
      return InvalidArgument(rel + ": symbolic links are not allowed in a session");
    if (it->is_regular_file()) {
      present[rel] = it->file_size();
      info.raw_bytes += it->file_size();
    }
  }

  HAZMAP_ASSIGN_OR_RETURN(std::string session_text, ReadText(dir / "session.json", "session.json"));
  Result<SessionManifest> manifest = ParseSessionJson(session_text, "session.json");
  if (!manifest.ok()) return manifest.status();
  info.manifest = std::move(manifest).value();

  for (const auto& [path, sha] : info.manifest.files) {
    if (!present.count(path)) {
      return InvalidArgument("session.json lists '" + path + "' but the session has no such file");
    }
    if (!options.verify_checksums) continue;
    std::string actual;
    if (auto known = options.known_sha256.find(path); known != options.known_sha256.end()) {
      actual = known->second;
    } else {
      HAZMAP_ASSIGN_OR_RETURN(std::string h, Sha256File(dir / path));
      actual = h;
    }
    if (actual != sha) {
      return InvalidArgument(path + ": sha256 " + actual + " does not match session.json's " + sha);
    }
  }
  for (const auto& [path, size] : present) {
    if (path != "session.json" && !info.manifest.files.count(path)) {
      return InvalidArgument(path + ": not listed in session.json's \"files\"");
    }
  }

  HAZMAP_ASSIGN_OR_RETURN(std::string calib,
                          ReadText(dir / "calibration.json", "calibration.json"));
  // The parts processing reads later are checked now, so a bad one fails the
  // commit with its reason rather than the job.
  HAZMAP_RETURN_IF_ERROR(ParseLidarFov(calib, "calibration.json").status());
  HAZMAP_ASSIGN_OR_RETURN(std::optional<CameraModel> camera,
                          ParseCameraModel(calib, "calibration.json"));
  if (present.count("camera/stamps.csv")) {
    if (!camera)
      return InvalidArgument(
          "camera/stamps.csv: the session has images but calibration.json "
          "has no \"camera\"");
    HAZMAP_RETURN_IF_ERROR(ValidateCameraFiles(dir, *camera));
  }
  if (present.count("gas.csv")) {
    Result<GasCalibration> gas_calib = ParseGasCalibration(calib, "calibration.json");
    if (!gas_calib.ok()) return gas_calib.status();
    HAZMAP_ASSIGN_OR_RETURN(std::string gas, ReadText(dir / "gas.csv", "gas.csv"));
    Result<GasLog> log = ParseGasCsv(gas, "gas.csv", info.manifest.gas_columns);
    if (!log.ok()) return log.status();
  }

  if (present.count("imu.csv")) {
    HAZMAP_ASSIGN_OR_RETURN(std::string imu, ReadText(dir / "imu.csv", "imu.csv"));
    Result<std::vector<ImuSample>> samples = ParseImuCsv(imu, "imu.csv");
    if (!samples.ok()) return samples.status();
  }

  HAZMAP_ASSIGN_OR_RETURN(std::string traj_text,
                          ReadText(dir / "trajectory.txt", "trajectory.txt"));
  Result<std::vector<StampedPose>> traj = ParseTumTrajectory(traj_text, "trajectory.txt");
  if (!traj.ok()) return traj.status();
  info.trajectory = std::move(traj).value();

  for (const auto& [path, size] : present) {
    if (path.rfind("lidar/", 0) != 0) continue;
    const std::string file = path.substr(6);
    if (!IsFrameName(file)) {
      return InvalidArgument(path + ": lidar frames must be named lidar/NNNNNN.pcd");
    }
    info.frame_paths.push_back(path);
  }
  if (info.frame_paths.empty()) return InvalidArgument("lidar/: no frames (lidar/NNNNNN.pcd)");
  if (info.frame_paths.size() > info.trajectory.size()) {
    return InvalidArgument(info.frame_paths[info.trajectory.size()] +
                           ": frame has no pose (trajectory.txt has " +
                           std::to_string(info.trajectory.size()) + " poses for " +
                           std::to_string(info.frame_paths.size()) + " frames)");
  }
  if (info.frame_paths.size() < info.trajectory.size()) {
    return InvalidArgument("trajectory.txt has " + std::to_string(info.trajectory.size()) +
                           " poses for " + std::to_string(info.frame_paths.size()) +
                           " lidar frames; format v1 needs one pose per frame");
  }
  for (const std::string& path : info.frame_paths) {
    HAZMAP_ASSIGN_OR_RETURN(PcdHeader h, ReadPcdHeader(dir / path, path));
    info.total_points += h.points;
  }
  return info;
}

Status WriteSessionJson(const fs::path& dir, const SessionManifest& manifest) {
  json files = json::object();
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       it != fs::recursive_directory_iterator(); it.increment(ec)) {
    const std::string rel = fs::relative(it->path(), dir).generic_string();
    if (it.depth() == 0 && IsBesideSession(rel)) {
      it.disable_recursion_pending();
      continue;
    }
    if (!it->is_regular_file()) continue;
    if (rel == "session.json") continue;
    HAZMAP_ASSIGN_OR_RETURN(std::string h, Sha256File(it->path()));
    files[rel] = h;
  }
  if (ec) return Internal("listing " + dir.string() + ": " + ec.message());
  json j = {{"format", kSessionFormat},    {"ship", manifest.ship},
            {"session", manifest.session}, {"rig", manifest.rig},
            {"started", manifest.started}, {"files", files}};
  if (!manifest.gas_columns.empty()) j["gas_columns"] = manifest.gas_columns;
  return storage::WriteFileAtomic(dir / "session.json", j.dump(2) + "\n");
}

std::string Iso8601Utc(double stamp_s) {
  const std::time_t t = std::time_t(stamp_s);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string NumberedPath(const char* dir, size_t index, const char* suffix) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%s/%06zu%s", dir, index, suffix);
  return buf;
}

std::vector<double> RowMajor16(const Eigen::Isometry3d& T) {
  std::vector<double> m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m.push_back(T.matrix()(r, c));
  return m;
}

std::string FormatTumTrajectory(const std::vector<StampedPose>& trajectory) {
  std::ostringstream out;
  out << "# stamp x y z qx qy qz qw (world <- lidar)\n" << std::setprecision(17);
  for (const StampedPose& p : trajectory) {
    const Eigen::Vector3d t = p.T_world_lidar.translation();
    const Eigen::Quaterniond q(p.T_world_lidar.rotation());
    out << std::fixed << std::setprecision(6) << p.stamp_s << std::defaultfloat
        << std::setprecision(17) << ' ' << t.x() << ' ' << t.y() << ' ' << t.z() << ' ' << q.x()
        << ' ' << q.y() << ' ' << q.z() << ' ' << q.w() << '\n';
  }
  return out.str();
}

Status WriteTumTrajectory(const fs::path& path, const std::vector<StampedPose>& trajectory) {
  return storage::WriteFileAtomic(path, FormatTumTrajectory(trajectory));
}

}  // namespace hazmap::ingest
