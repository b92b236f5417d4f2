#include "pipeline/process_options.h"

#include "pipeline/option_keys.h"

namespace hazmap::pipeline {
namespace {

// Every option's JSON key and where it lives.
OptionKeys KeysOf(ProcessOptions& o) {
  OptionKeys keys("processing options");
  keys.Add("voxel_size_m", &o.accumulate.voxel_size_m)
      .Add("min_range_m", &o.accumulate.min_range_m)
      .Add("max_range_m", &o.accumulate.max_range_m)
      .Add("grid_voxel_size_m", &o.grid.grid_voxel_size_m)
      .Add("denoise_outer_voxel_m", &o.denoise_options.outer_voxel_m)
      .Add("denoise_inner_voxel_m", &o.denoise_options.inner_voxel_m)
      .Add("denoise_sigma_cells", &o.denoise_options.gaussian_sigma_cells)
      .Add("denoise_target_density_pts_cm3", &o.denoise_options.target_density_pts_cm3)
      .Add("denoise_max_shift_m", &o.denoise_options.max_shift_m)
      .Add("denoise_ridge_ratio", &o.denoise_options.ridge_ratio)
      .Add("outlier_std_ratio", &o.outliers.std_ratio)
      .Add("outlier_search_radius_m", &o.outliers.search_radius_m)
      .Add("refine_map_voxel_m", &o.refine_options.map_voxel_m)
      .Add("refine_map_cell_m", &o.refine_options.map_cell_m)
      .Add("refine_source_voxel_m", &o.refine_options.source_voxel_m)
      .Add("refine_max_correction_m", &o.refine_options.max_correction_m)
      .Add("refine_max_correction_deg", &o.refine_options.max_correction_deg)
      .Add("refine_min_inlier_share", &o.refine_options.min_inlier_share)
      .Add("fusion_distance_share", &o.fusion_options.fusion.distance_share)
      .Add("label_voxel_m", &o.labels.voxel_m)
      .Add("gas_cell_m", &o.gas_options.map.cell_m)
      .Add("gas_kernel_sigma_m", &o.gas_options.map.kernel_sigma_m)
      .Add("gas_relative_threshold", &o.gas_options.hotspots.relative_threshold)
      .Add("gas_min_volume_m3", &o.gas_options.hotspots.min_volume_m3)
      .Add("deskew", &o.deskew)
      .Add("denoise_across_surface_only", &o.denoise_options.across_surface_only)
      .Add("refine", &o.refine)
      .Add("denoise", &o.denoise)
      .Add("outliers", &o.remove_outliers)
      .Add("normals", &o.normals)
      .Add("fusion", &o.fusion)
      .Add("evidence", &o.evidence)
      .Add("gas", &o.gas)
      .Add("gas_compensate_lag", &o.gas_options.compensate_lag)
      .Add("keep_raw", &o.keep_raw)
      .Add("denoise_window", &o.denoise_options.gaussian_window)
      .Add("denoise_iterations", &o.denoise_options.max_iterations)
      .Add("outlier_k", &o.outliers.k)
      .Add("outlier_statistics_step", &o.outliers.statistics_step)
      .Add("normal_k", &o.normal_options.k)
      .Add("refine_iterations", &o.refine_options.max_iterations)
      .Add("refine_map_window_frames", &o.refine_options.map_window_frames)
      .Add("refine_map_faces", &o.refine_options.map_faces);
  return keys;
}

}  // namespace

Status ProcessOptions::Validate() const {
  HAZMAP_RETURN_IF_ERROR(accumulate.Validate());
  HAZMAP_RETURN_IF_ERROR(grid.Validate());
  HAZMAP_RETURN_IF_ERROR(refine_options.Validate());
  HAZMAP_RETURN_IF_ERROR(labels.Validate());
  HAZMAP_RETURN_IF_ERROR(gas_options.map.Validate());
  // The stages that run check their own too.
  if (deskew) HAZMAP_RETURN_IF_ERROR(deskew_options.Validate());
  if (denoise) HAZMAP_RETURN_IF_ERROR(denoise_options.Validate());
  if (remove_outliers) HAZMAP_RETURN_IF_ERROR(outliers.Validate());
  if (normals) HAZMAP_RETURN_IF_ERROR(normal_options.Validate());
  if (gas) HAZMAP_RETURN_IF_ERROR(gas_options.hotspots.Validate());
  return Status::Ok();
}

std::string ProcessOptionsToJson(const ProcessOptions& options) {
  ProcessOptions o = options;
  return KeysOf(o).ToJson();
}

Result<ProcessOptions> ProcessOptionsFromJson(const std::string& text, const ProcessOptions& base) {
  ProcessOptions o = base;
  HAZMAP_RETURN_IF_ERROR(KeysOf(o).Apply(text));
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  return o;
}

}  // namespace hazmap::pipeline
