#include "pipeline/process_options.h"

#include <nlohmann/json.hpp>

#include <utility>
#include <vector>

namespace hazmap::pipeline {
namespace {

using nlohmann::json;

// Every option's JSON key and where it lives.
struct Keys {
  std::vector<std::pair<const char*, double*>> numbers;
  std::vector<std::pair<const char*, bool*>> flags;
  std::vector<std::pair<const char*, int*>> integers;
};

Keys KeysOf(ProcessOptions& o) {
  return {{{"voxel_size_m", &o.accumulate.voxel_size_m},
           {"min_range_m", &o.accumulate.min_range_m},
           {"max_range_m", &o.accumulate.max_range_m},
           {"grid_voxel_size_m", &o.grid.grid_voxel_size_m},
           {"denoise_outer_voxel_m", &o.denoise_options.outer_voxel_m},
           {"denoise_inner_voxel_m", &o.denoise_options.inner_voxel_m},
           {"denoise_sigma_cells", &o.denoise_options.gaussian_sigma_cells},
           {"denoise_target_density_pts_cm3", &o.denoise_options.target_density_pts_cm3},
           {"denoise_max_shift_m", &o.denoise_options.max_shift_m},
           {"denoise_ridge_ratio", &o.denoise_options.ridge_ratio},
           {"outlier_std_ratio", &o.outliers.std_ratio},
           {"outlier_search_radius_m", &o.outliers.search_radius_m},
           {"refine_map_voxel_m", &o.refine_options.map_voxel_m},
           {"refine_map_cell_m", &o.refine_options.map_cell_m},
           {"refine_source_voxel_m", &o.refine_options.source_voxel_m},
           {"refine_max_correction_m", &o.refine_options.max_correction_m},
           {"refine_max_correction_deg", &o.refine_options.max_correction_deg},
           {"refine_min_inlier_share", &o.refine_options.min_inlier_share},
           {"fusion_distance_share", &o.fusion_options.fusion.distance_share},
           {"label_voxel_m", &o.labels.voxel_m},
           {"gas_cell_m", &o.gas_options.map.cell_m},
           {"gas_kernel_sigma_m", &o.gas_options.map.kernel_sigma_m},
           {"gas_relative_threshold", &o.gas_options.hotspots.relative_threshold},
           {"gas_min_volume_m3", &o.gas_options.hotspots.min_volume_m3}},
          {{"deskew", &o.deskew},
           {"denoise_across_surface_only", &o.denoise_options.across_surface_only},
           {"refine", &o.refine},
           {"denoise", &o.denoise},
           {"outliers", &o.remove_outliers},
           {"normals", &o.normals},
           {"fusion", &o.fusion},
           {"evidence", &o.evidence},
           {"gas", &o.gas},
           {"gas_compensate_lag", &o.gas_options.compensate_lag},
           {"keep_raw", &o.keep_raw}},
          {{"denoise_window", &o.denoise_options.gaussian_window},
           {"denoise_iterations", &o.denoise_options.max_iterations},
           {"outlier_k", &o.outliers.k},
           {"outlier_statistics_step", &o.outliers.statistics_step},
           {"normal_k", &o.normal_options.k},
           {"refine_iterations", &o.refine_options.max_iterations},
           {"refine_map_window_frames", &o.refine_options.map_window_frames},
           {"refine_map_faces", &o.refine_options.map_faces}}};
}

}  // namespace

std::string ProcessOptionsToJson(const ProcessOptions& options) {
  ProcessOptions o = options;
  json j = json::object();
  const Keys k = KeysOf(o);
  for (const auto& [name, v] : k.numbers) j[name] = *v;
  for (const auto& [name, v] : k.flags) j[name] = *v;
  for (const auto& [name, v] : k.integers) j[name] = *v;
  return j.dump();
}

Result<ProcessOptions> ProcessOptionsFromJson(const std::string& text, const ProcessOptions& base) {
  ProcessOptions o = base;
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
    return InvalidArgument(std::string("processing options: ") + e.what());
  }
  if (!j.is_object()) return InvalidArgument("processing options must be a JSON object");
  const Keys keys = KeysOf(o);
  for (const auto& [key, value] : j.items()) {
    bool known = false;
    for (const auto& [name, v] : keys.numbers)
      if (key == name) {
        if (!value.is_number())
          return InvalidArgument("processing options: '" + key + "' must be a number");
        *v = value.get<double>();
        known = true;
      }
    for (const auto& [name, v] : keys.flags)
      if (key == name) {
        if (!value.is_boolean())
          return InvalidArgument("processing options: '" + key + "' must be true or false");
        *v = value.get<bool>();
        known = true;
      }
    for (const auto& [name, v] : keys.integers)
      if (key == name) {
        if (!value.is_number_integer())
          return InvalidArgument("processing options: '" + key + "' must be an integer");
        *v = value.get<int>();
        known = true;
      }
    if (!known) return InvalidArgument("processing options: unknown key '" + key + "'");
  }
  HAZMAP_RETURN_IF_ERROR(reconstruction::VoxelAccumulator::Validate(o.accumulate));
  if (!(o.grid.grid_voxel_size_m > 0)) return InvalidArgument("grid_voxel_size_m must be > 0");
  if (!(o.labels.voxel_m >= 0.005 && o.labels.voxel_m <= 1.0))
    return InvalidArgument("label_voxel_m must be in 0.005 .. 1 m");
  if (!(o.gas_options.map.cell_m > 0) || !(o.gas_options.map.kernel_sigma_m > 0))
    return InvalidArgument("gas_cell_m and gas_kernel_sigma_m must be > 0");
  const reconstruction::RefineOptions& r = o.refine_options;
  if (!(r.map_voxel_m > 0) || !(r.source_voxel_m > 0))
    return InvalidArgument("refine_map_voxel_m and refine_source_voxel_m must be > 0");
  if (!(r.map_cell_m >= 0 && r.map_cell_m < r.map_voxel_m))
    return InvalidArgument(
        "refine_map_cell_m must be at least 0 (0: every point) and below refine_map_voxel_m");
  if (r.map_faces < 1 || r.map_faces > reconstruction::RefineOptions::kMaxMapFaces)
    return InvalidArgument("refine_map_faces must be in 1 .. " +
                           std::to_string(reconstruction::RefineOptions::kMaxMapFaces));
  return o;
}

}  // namespace hazmap::pipeline
