# Algorithms on in-memory types. No RPC, no SQLite, no file formats.
add_library(hazmap_processing STATIC status.cpp region.cpp accumulate.cpp)
add_library(hazmap::processing ALIAS hazmap_processing)
target_include_directories(hazmap_processing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hazmap_processing PUBLIC Eigen3::Eigen)
hazmap_target_warnings(hazmap_processing)
