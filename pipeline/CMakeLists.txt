# A session's processing job: ingest -> processing -> storage.
add_library(hazmap_pipeline STATIC process_session.cpp visible_points.cpp gas_mapping.cpp)
add_library(hazmap::pipeline ALIAS hazmap_pipeline)
target_link_libraries(hazmap_pipeline
  PUBLIC hazmap::processing hazmap::storage hazmap::storage_vdb hazmap::ingest
  PRIVATE nlohmann_json::nlohmann_json)
hazmap_target_warnings(hazmap_pipeline)
