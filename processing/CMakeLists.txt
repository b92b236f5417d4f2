# Algorithms on in-memory types. No RPC, no SQLite, no file formats. One folder
# a concept, each with its namespace (core/ is the project's vocabulary, in hazmap).
add_library(hazmap_processing STATIC
  core/status.cpp core/region.cpp core/trajectory.cpp core/camera.cpp core/huge_pages.cpp
  spatial/cell_index.cpp spatial/k_nearest.cpp spatial/delaunay.cpp
  reconstruction/accumulate.cpp reconstruction/deskew.cpp reconstruction/denoise.cpp
  reconstruction/denoise_avx512.cpp
  reconstruction/statistical_outliers.cpp
  reconstruction/refine.cpp reconstruction/normals.cpp
  visibility/visibility.cpp
  fusion/fusion.cpp fusion/label_map.cpp fusion/label_index.cpp
  gas/gas_map.cpp
  planning/deck_slice.cpp planning/skeleton.cpp planning/compartments.cpp
  planning/path_planner.cpp planning/collision.cpp
  ihm/ship_frame.cpp ihm/ihm_location.cpp ihm/hazard_materials.cpp ihm/linking.cpp)
add_library(hazmap::processing ALIAS hazmap_processing)
target_include_directories(hazmap_processing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hazmap_processing PUBLIC Eigen3::Eigen PRIVATE TBB::tbb)
hazmap_target_warnings(hazmap_processing)
# The denoiser's convolutions, the neighbour search's distance loops and the outlier
# removal's compaction vectorise at -O3;
# square roots only without errno (never read here).
set_source_files_properties(reconstruction/denoise.cpp reconstruction/denoise_avx512.cpp
  reconstruction/statistical_outliers.cpp
  spatial/cell_index.cpp spatial/k_nearest.cpp
  PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno")
