#include "ingest/imu.h"

#include <nlohmann/json.hpp>

#include "ingest/session.h"

#include <array>
#include <cmath>
#include <sstream>

namespace hazmap::ingest {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr std::array<const char*, 7> kColumns = {"stamp", "ax", "ay", "az", "gx", "gy", "gz"};

}  // namespace

Result<std::vector<ImuSample>> ParseImuCsv(const std::string& text, const std::string& name) {
  std::istringstream in(text);
  std::string line;
  if (!std::getline(in, line)) return InvalidArgument(name + ": empty (expected a header line)");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  std::string expected;
  for (const char* c : kColumns) expected += std::string(expected.empty() ? "" : ",") + c;
  if (line != expected)
    return InvalidArgument(name + " line 1: the header must be \"" + expected + "\", not \"" +
                           line + "\"");
  std::vector<ImuSample> out;
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::string where = name + " line " + std::to_string(line_no);
    std::array<double, kColumns.size()> v{};
    std::istringstream cells(line);
    std::string cell;
    size_t k = 0;
    for (; std::getline(cells, cell, ','); ++k) {
      if (k >= kColumns.size())
        return InvalidArgument(where + ": more than " + std::to_string(kColumns.size()) + " cells");
      size_t used = 0;
      try {
        v[k] = std::stod(cell, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used == 0 || used != cell.size() || !std::isfinite(v[k]))
        return InvalidArgument(where + ", column \"" + kColumns[k] + "\": \"" + cell +
                               "\" is not a finite number");
    }
    if (k != kColumns.size())
      return InvalidArgument(where + ": " + std::to_string(k) + " cells, the header has " +
                             std::to_string(kColumns.size()));
    if (!out.empty() && !(v[0] > out.back().stamp_s))
      return InvalidArgument(where + ": stamp is not after the previous line's");
    out.push_back({v[0], {v[1], v[2], v[3]}, {v[4], v[5], v[6]}});
  }
  return out;
}

Result<std::optional<std::vector<reconstruction::ImuMotionSample>>> ReadImuInLidarAxes(
    const fs::path& dir) {
  std::error_code ec;
  if (!fs::exists(dir / "imu.csv", ec))
    return std::optional<std::vector<reconstruction::ImuMotionSample>>();
  HAZMAP_ASSIGN_OR_RETURN(std::string csv, ReadText(dir / "imu.csv", "imu.csv"));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ImuSample> imu, ParseImuCsv(csv, "imu.csv"));
  Eigen::Matrix3d R_lidar_imu = Eigen::Matrix3d::Identity();
  HAZMAP_ASSIGN_OR_RETURN(std::string calib,
                          ReadText(dir / "calibration.json", "calibration.json"));
  try {
    const json j = json::parse(calib);
    if (j.contains("T_lidar_imu")) {
      const json& t = j["T_lidar_imu"];  // 4x4 row-major, checked at validation
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) R_lidar_imu(r, c) = t.at(size_t(4 * r + c)).get<double>();
    }
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("calibration.json: T_lidar_imu: ") + e.what());
  }
  std::vector<reconstruction::ImuMotionSample> out;
  out.reserve(imu.size());
  for (const ImuSample& s : imu)
    out.push_back({s.stamp_s, R_lidar_imu * s.gyro_rad_s, R_lidar_imu * s.accel_mps2});
  return std::optional<std::vector<reconstruction::ImuMotionSample>>(std::move(out));
}

}  // namespace hazmap::ingest
