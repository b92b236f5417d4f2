# A session's processing job: ingest -> processing -> storage.
add_library(hazmap_pipeline STATIC process_session.cpp process_options.cpp option_keys.cpp frame_loop.cpp visible_points.cpp gas_mapping.cpp map_render.cpp image_fusion.cpp label_layer.cpp evidence.cpp deck_planning.cpp)
add_library(hazmap::pipeline ALIAS hazmap_pipeline)
target_link_libraries(hazmap_pipeline
  PUBLIC hazmap::processing hazmap::storage hazmap::storage_vdb hazmap::ingest
  PRIVATE nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs TBB::tbb)
target_include_directories(hazmap_pipeline SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
hazmap_target_warnings(hazmap_pipeline)
