#include "pipeline/process_session.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>

#include "ingest/pcd.h"
#include "storage/files.h"

namespace hazmap::pipeline {
namespace {

using nlohmann::json;

// Job fractions at which each stage ends.
constexpr double kAccumulateEnd = 0.9;

}  // namespace

std::string ProcessOptionsToJson(const ProcessOptions& o) {
  return json{{"voxel_size_m", o.accumulate.voxel_size_m},
              {"min_range_m", o.accumulate.min_range_m},
              {"max_range_m", o.accumulate.max_range_m},
              {"grid_voxel_size_m", o.grid.grid_voxel_size_m}}
      .dump();
}

Result<ProcessOptions> ProcessOptionsFromJson(const std::string& text) {
  ProcessOptions o;
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    return InvalidArgument(std::string("processing options: ") + e.what());
  }
  if (!j.is_object()) return InvalidArgument("processing options must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    double* target = key == "voxel_size_m"        ? &o.accumulate.voxel_size_m
                     : key == "min_range_m"       ? &o.accumulate.min_range_m
                     : key == "max_range_m"       ? &o.accumulate.max_range_m
                     : key == "grid_voxel_size_m" ? &o.grid.grid_voxel_size_m
                                                  : nullptr;
    if (!target) return InvalidArgument("processing options: unknown key '" + key + "'");
    if (!value.is_number())
      return InvalidArgument("processing options: '" + key + "' must be a number");
    *target = value.get<double>();
  }
  HAZMAP_RETURN_IF_ERROR(VoxelAccumulator::Validate(o.accumulate));
  if (!(o.grid.grid_voxel_size_m > 0)) return InvalidArgument("grid_voxel_size_m must be > 0");
  return o;
}

Result<storage::MapRecord> ProcessSession(const std::filesystem::path& raw_dir,
                                          const std::vector<storage::FrameRecord>& frames,
                                          const std::filesystem::path& map_dir,
                                          const ProcessOptions& options,
                                          const JobProgress& progress) {
  HAZMAP_RETURN_IF_ERROR(VoxelAccumulator::Validate(options.accumulate));
  auto report = [&](std::string_view stage, double f, std::string_view msg) {
    if (progress.report) progress.report(stage, f, msg);
  };
  auto cancelled = [&] { return progress.is_cancelled && progress.is_cancelled(); };
  if (frames.empty()) return InvalidArgument("session has no frames");

  VoxelAccumulator acc(options.accumulate);
  uint64_t points_read = 0;
  auto last_report = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  for (size_t i = 0; i < frames.size(); ++i) {
    if (cancelled()) return Cancelled("processing cancelled at frame " + std::to_string(i));
    Result<PointCloud> cloud = ingest::ReadPcd(raw_dir / frames[i].path, frames[i].path);
    if (!cloud.ok()) return cloud.status();
    points_read += cloud->size();
    HAZMAP_RETURN_IF_ERROR(acc.Add(*cloud, frames[i].pose.T_world_lidar));
    const auto now = std::chrono::steady_clock::now();
    if (now - last_report > std::chrono::milliseconds(200) || i + 1 == frames.size()) {
      last_report = now;
      report("accumulate", kAccumulateEnd * double(i + 1) / double(frames.size()),
             "frame " + std::to_string(i + 1) + "/" + std::to_string(frames.size()) + ", " +
                 std::to_string(acc.voxel_count()) + " voxels");
    }
  }
  if (cancelled()) return Cancelled("processing cancelled before writing the map");
  PointCloud world = acc.Extract();
  // Frames with no points at all (a gas-only flight) give an empty map; frames
  // whose points were all filtered out are an error the user must see.
  if (world.size() == 0 && points_read > 0)
    return InvalidArgument("no valid points in any frame (all out of range?)");

  report("write", kAccumulateEnd, "writing " + std::to_string(world.size()) + " points");
  std::error_code ec;
  std::filesystem::create_directories(map_dir, ec);
  if (ec) return Internal("create " + map_dir.string() + ": " + ec.message());
  storage::PointGridOptions grid = options.grid;
  grid.source_voxel_size_m = options.accumulate.voxel_size_m;
  HAZMAP_RETURN_IF_ERROR(storage::WritePointGrid(map_dir / kPointsGrid, world, grid));

  storage::MapRecord map;
  map.point_count = world.size();
  map.voxel_size_m = options.accumulate.voxel_size_m;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (const Eigen::Vector3f& p : world.xyz_m) {
    lo = lo.cwiseMin(p.cast<double>());
    hi = hi.cwiseMax(p.cast<double>());
  }
  map.bounds_min_m = lo;
  map.bounds_max_m = hi;
  if (world.has_intensity()) map.attributes.push_back("intensity");
  map.file = kPointsGridFile;
  const json manifest = {{"format", "hazmap-map/1"},
                         {"stages", {"accumulate"}},
                         {"options", json::parse(ProcessOptionsToJson(options))},
                         {"frames", frames.size()},
                         {"points_in", acc.points_added()},
                         {"points", world.size()},
                         {"files", {{"points", kPointsGrid}}}};
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(map_dir / kMapManifest, manifest.dump(2) + "\n"));
  report("done", 1.0,
         std::to_string(world.size()) + " points from " + std::to_string(acc.points_added()) +
             " in " + std::to_string(frames.size()) + " frames");
  return map;
}

}  // namespace hazmap::pipeline
