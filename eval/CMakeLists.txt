# Scores maps against the simulator's ground truth (`hazmap eval`).
add_library(hazmap_eval STATIC metrics.cpp evaluate.cpp)
add_library(hazmap::eval ALIAS hazmap_eval)
target_link_libraries(hazmap_eval
  PUBLIC hazmap::sim nlohmann_json::nlohmann_json
  PRIVATE hazmap::ingest hazmap::pipeline hazmap::storage_vdb TBB::tbb opencv_core opencv_imgcodecs)
target_include_directories(hazmap_eval SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
hazmap_target_warnings(hazmap_eval)
