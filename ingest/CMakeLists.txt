# Session format v1: readers, validators, importers.
add_library(hazmap_ingest STATIC sha256.cpp session.cpp pcd.cpp importers.cpp import_recordings.cpp png.cpp gas.cpp imu.cpp camera.cpp ihm_file.cpp)
add_library(hazmap::ingest ALIAS hazmap_ingest)
target_link_libraries(hazmap_ingest
  PUBLIC hazmap::processing hazmap::storage
  PRIVATE nlohmann_json::nlohmann_json OpenSSL::Crypto hazmap::pcl opencv_core opencv_imgcodecs)
target_include_directories(hazmap_ingest SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
hazmap_target_warnings(hazmap_ingest)
