#include "ingest/gas.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "ingest/session.h"

namespace hazmap::ingest {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

bool IsConcentrationUnit(std::string unit) {
  for (char& c : unit) c = char(std::tolower(static_cast<unsigned char>(c)));
  static const std::set<std::string> kUnits = {"ppm", "ppb", "%lel", "%vol", "mg/m3", "mg/m^3"};
  return kUnits.count(unit) != 0;
}

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

}  // namespace

const GasColumn* GasLog::Find(const std::string& species) const {
  for (const GasColumn& c : columns)
    if (c.concentration && (c.name == species || c.name.rfind(species + "_", 0) == 0)) return &c;
  return nullptr;
}

Result<GasCalibration> ParseGasCalibration(const std::string& text, const std::string& name) {
  GasCalibration c;
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
    return InvalidArgument(name + ": invalid JSON: " + e.what());
  }
  if (!j.contains("gas")) return c;
  const json& g = j["gas"];
  if (!g.is_object()) return InvalidArgument(name + ": \"gas\" must be an object");
  if (g.contains("inlet_position_m")) {
    const json& p = g["inlet_position_m"];
    if (!p.is_array() || p.size() != 3 || !p[0].is_number() || !p[1].is_number() ||
        !p[2].is_number())
      return InvalidArgument(name + ": gas.inlet_position_m must be [x, y, z] in metres");
    c.inlet_lidar_m = {p[0].get<double>(), p[1].get<double>(), p[2].get<double>()};
  }
  if (g.contains("t90_s")) {
    if (!g["t90_s"].is_number() || !(g["t90_s"].get<double>() >= 0) ||
        g["t90_s"].get<double>() > 600)
      return InvalidArgument(name + ": gas.t90_s must be a number of seconds in [0, 600]");
    c.t90_s = g["t90_s"].get<double>();
  }
  return c;
}

Result<GasLog> ParseGasCsv(const std::string& text, const std::string& name,
                           const std::map<std::string, std::string>& declared) {
  std::istringstream in(text);
  std::string line;
  if (!std::getline(in, line)) return InvalidArgument(name + ": empty (expected a header line)");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  const std::vector<std::string> header = SplitCsv(line);
  if (header.empty() || header[0] != "stamp")
    return InvalidArgument(name + " line 1: the first column must be \"stamp\"");
  GasLog log;
  std::set<std::string> seen;
  for (size_t k = 1; k < header.size(); ++k) {
    auto it = declared.find(header[k]);
    if (it == declared.end())
      return InvalidArgument(name + " line 1: column \"" + header[k] +
                             "\" is not declared in session.json's gas_columns");
    if (!seen.insert(header[k]).second)
      return InvalidArgument(name + " line 1: column \"" + header[k] + "\" appears twice");
    log.columns.push_back({header[k], it->second, IsConcentrationUnit(it->second), {}});
  }
  for (const auto& [column, unit] : declared)
    if (!seen.count(column))
      return InvalidArgument(name + " line 1: session.json declares gas column \"" + column +
                             "\" but the header lacks it");
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::vector<std::string> cells = SplitCsv(line);
    const std::string where = name + " line " + std::to_string(line_no);
    if (cells.size() != header.size())
      return InvalidArgument(where + ": " + std::to_string(cells.size()) +
                             " cells, the header has " + std::to_string(header.size()));
    for (size_t k = 0; k < cells.size(); ++k) {
      size_t used = 0;
      double v = 0;
      try {
        v = std::stod(cells[k], &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used == 0 || used != cells[k].size() || !std::isfinite(v))
        return InvalidArgument(where + ", column \"" + header[k] + "\": \"" + cells[k] +
                               "\" is not a finite number");
      if (k == 0) {
        if (!log.stamp_s.empty() && !(v > log.stamp_s.back()))
          return InvalidArgument(where + ": stamp " + cells[k] +
                                 " is not after the previous line's");
        log.stamp_s.push_back(v);
      } else {
        log.columns[k - 1].value.push_back(v);
      }
    }
  }
  return log;
}

Result<std::optional<GasSession>> ReadGasSession(const fs::path& dir) {
  std::error_code ec;
  if (!fs::exists(dir / "gas.csv", ec)) return std::optional<GasSession>();
  auto read = [](const fs::path& p) -> Result<std::string> {
    std::ifstream in(p, std::ios::binary);
    if (!in) return NotFound(p.filename().string() + ": cannot be read");
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
  };
  HAZMAP_ASSIGN_OR_RETURN(std::string manifest_text, read(dir / "session.json"));
  HAZMAP_ASSIGN_OR_RETURN(SessionManifest manifest,
                          ParseSessionJson(manifest_text, "session.json"));
  HAZMAP_ASSIGN_OR_RETURN(std::string calib_text, read(dir / "calibration.json"));
  HAZMAP_ASSIGN_OR_RETURN(GasCalibration calib,
                          ParseGasCalibration(calib_text, "calibration.json"));
  HAZMAP_ASSIGN_OR_RETURN(std::string csv, read(dir / "gas.csv"));
  Result<GasLog> log = ParseGasCsv(csv, "gas.csv", manifest.gas_columns);
  if (!log.ok()) return log.status();
  return std::optional<GasSession>(GasSession{calib, std::move(log).value()});
}

}  // namespace hazmap::ingest
