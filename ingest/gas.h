// gas.csv and calibration.json's "gas" part (README, "Session format").
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "processing/core/status.h"

namespace hazmap::ingest {

struct GasCalibration {
  Eigen::Vector3d inlet_lidar_m = Eigen::Vector3d::Zero();  // "inlet_position_m"
  double t90_s = 0;  // "t90_s"; 0 when the session does not say (no lag compensation)
};

// One column of gas.csv.
struct GasColumn {
  std::string name;            // as in the header, e.g. "CH4_ppm"
  std::string unit;            // from session.json's gas_columns
  bool concentration = false;  // a gas (ppm, ppb, %LEL, %vol, mg/m3), not e.g. temperature
  std::vector<double> value;
};

struct GasLog {
  std::vector<double> stamp_s;
  std::vector<GasColumn> columns;
  // The concentration column `species` names: the column itself or its name
  // before the unit suffix ("CH4" for "CH4_ppm"). Null when none matches.
  const GasColumn* Find(const std::string& species) const;
};

// calibration.json's "gas" object; absent entries keep the defaults.
Result<GasCalibration> ParseGasCalibration(const std::string& text, const std::string& name);

// The header must be "stamp" and then exactly the columns session.json
// declares (in any order); stamps strictly increasing; every cell finite.
// Errors name the line and column.
Result<GasLog> ParseGasCsv(const std::string& text, const std::string& name,
                           const std::map<std::string, std::string>& declared_columns);

struct GasSession {
  GasCalibration calibration;
  GasLog log;
};
// gas.csv with its calibration and units from session_dir; nullopt when the
// session has no gas.csv.
Result<std::optional<GasSession>> ReadGasSession(const std::filesystem::path& session_dir);

}  // namespace hazmap::ingest
