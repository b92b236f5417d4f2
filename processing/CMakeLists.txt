# Algorithms on in-memory types. No RPC, no SQLite, no file formats.
add_library(hazmap_processing STATIC status.cpp region.cpp accumulate.cpp deskew.cpp denoise.cpp refine.cpp
  visibility.cpp gas_map.cpp camera.cpp fusion.cpp label_map.cpp label_index.cpp
  neighbours.cpp huge_pages.cpp normals.cpp ship_frame.cpp ihm_location.cpp hazard_materials.cpp delaunay.cpp deck_slice.cpp skeleton.cpp compartments.cpp path_planner.cpp collision.cpp)
add_library(hazmap::processing ALIAS hazmap_processing)
target_include_directories(hazmap_processing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hazmap_processing PUBLIC Eigen3::Eigen PRIVATE TBB::tbb)
hazmap_target_warnings(hazmap_processing)
# The denoiser's convolutions and the neighbour search's distance loops vectorise at -O3;
# square roots only without errno (never read here).
set_source_files_properties(denoise.cpp neighbours.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno")
