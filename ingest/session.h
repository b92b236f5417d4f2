// Rig session format v1 (README, "Session format"): reading and validation.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"
#include "processing/visibility/visibility.h"

namespace hazmap::ingest {

inline constexpr const char* kSessionFormat = "hazmap-session/1";

struct SessionManifest {
  std::string ship;
  std::string session;
  std::string rig;
  std::string started;                       // ISO-8601
  std::map<std::string, std::string> files;  // relative path -> sha256
  // gas.csv's columns besides "stamp" -> unit, e.g. {"CH4_ppm": "ppm"}.
  std::map<std::string, std::string> gas_columns;
};

// Top-level directories a session directory may carry that are never part of
// the session: the simulator's ground truth, and the ship's documents (the
// IHM and ship definition, sent through HazardService). Not listed in
// session.json, never uploaded.
inline constexpr const char* kTruthDirName = "truth";
inline constexpr const char* kShipDocumentsDirName = "ihm";
inline bool IsBesideSession(const std::string& top_level_name) {
  return top_level_name == kTruthDirName || top_level_name == kShipDocumentsDirName;
}

struct SessionInfo {
  SessionManifest manifest;
  std::vector<std::string> frame_paths;  // "lidar/NNNNNN.pcd", in frame order
  std::vector<StampedPose> trajectory;   // one per frame
  uint64_t total_points = 0;             // from the PCD headers
  uint64_t raw_bytes = 0;
};

// Checks an upload path: relative, '/'-separated, no '..', '.', empty or
// hidden components, no backslashes or NUL. Returns the path unchanged when valid.
Status ValidateRelativePath(const std::string& path);

// A session file's whole text; NOT_FOUND naming `name` when it cannot be read.
Result<std::string> ReadText(const std::filesystem::path& path, const std::string& name);

Result<SessionManifest> ParseSessionJson(const std::string& text, const std::string& name);
Status ValidateCalibrationJson(const std::string& text, const std::string& name);
// The lidar's field of view and range limits from calibration.json ("lidar":
// "fov_deg" {vertical_min, vertical_max, horizontal}, "range_m" {min, max});
// missing entries keep LidarFov's defaults.
Result<visibility::LidarFov> ParseLidarFov(const std::string& text, const std::string& name);
Result<visibility::LidarFov> ReadLidarFov(const std::filesystem::path& session_dir);
// TUM: "stamp x y z qx qy qz qw" per line; '#' comments. Stamps strictly
// increasing, all values finite, quaternions of unit norm (1e-3).
Result<std::vector<StampedPose>> ParseTumTrajectory(const std::string& text,
                                                    const std::string& name);
Result<std::vector<StampedPose>> ReadTumTrajectory(const std::filesystem::path& path);

struct ValidateOptions {
  // sha256 per relative path already verified by the caller (an upload); files
  // not in it are hashed here.
  std::map<std::string, std::string> known_sha256;
  // Off for readers of a session already validated once (benchmarks, queries):
  // everything but the checksums is still checked.
  bool verify_checksums = true;
};

// Validates a whole session directory: required files, session.json's file
// list and checksums, calibration, trajectory, every lidar frame's header, one
// pose per frame; refuses symbolic links. Does not read point bodies.
Result<SessionInfo> ValidateSessionDir(const std::filesystem::path& dir,
                                       const ValidateOptions& options = {});

// Writes session.json for the files already in `dir` (except truth/), hashing them.
Status WriteSessionJson(const std::filesystem::path& dir, const SessionManifest& manifest);

// For writers of sessions: a UTC ISO-8601 time (session.json's "started") and
// a transform as the 16 row-major numbers calibration.json holds.
std::string Iso8601Utc(double stamp_s);
std::vector<double> RowMajor16(const Eigen::Isometry3d& T);
// "dir/NNNNNN<suffix>", the numbered file names of lidar/, camera/ and labels/.
std::string NumberedPath(const char* dir, size_t index, const char* suffix);

// A trajectory in TUM format (stamps to the microsecond, 17 digits for the
// pose), as WriteTumTrajectory writes it; ParseTumTrajectory reads it back.
std::string FormatTumTrajectory(const std::vector<StampedPose>& trajectory);
// Writes trajectory.txt in TUM format.
Status WriteTumTrajectory(const std::filesystem::path& path,
                          const std::vector<StampedPose>& trajectory);

}  // namespace hazmap::ingest
