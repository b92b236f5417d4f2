# The rig simulator and its ground truth (`hazmap simulate`, `hazmap eval`).
add_library(hazmap_sim STATIC scene.cpp ship.cpp walk.cpp sensors.cpp gas.cpp truth.cpp ihm_sample.cpp simulate.cpp)
add_library(hazmap::sim ALIAS hazmap_sim)
target_link_libraries(hazmap_sim
  PUBLIC hazmap::processing hazmap::ingest
  PRIVATE hazmap::storage nlohmann_json::nlohmann_json TBB::tbb)
hazmap_target_warnings(hazmap_sim)
