# hazmap-bench: figures side by side with reference libraries, measured in the
# same run. The only target that links Open3D, PCL's registration and filters.
find_package(Open3D CONFIG REQUIRED)
foreach(lib pcl_registration pcl_filters pcl_search pcl_kdtree pcl_features pcl_sample_consensus)
  find_library(BENCH_${lib} ${lib} REQUIRED)
  list(APPEND BENCH_PCL_LIBRARIES ${BENCH_${lib}})
endforeach()
find_library(BENCH_FLANN flann_cpp REQUIRED)
find_package(CGAL REQUIRED)
add_executable(hazmap-bench main.cpp visibility_bench.cpp reconstruction_bench.cpp planes_bench.cpp gas_bench.cpp fusion_bench.cpp queries_bench.cpp
  planning_bench.cpp)
target_link_libraries(hazmap-bench PRIVATE
  hazmap::pipeline hazmap::sim hazmap::eval hazmap::client hazmap::pcl ${BENCH_PCL_LIBRARIES}
  ${BENCH_FLANN} Open3D::Open3D CGAL::CGAL TBB::tbb CLI11::CLI11 nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs)
hazmap_target_warnings(hazmap-bench)
# GCC 12 reports a false -Warray-bounds inside Eigen's SSE loads as PCL's
# registration templates instantiate them in float.
set_source_files_properties(reconstruction_bench.cpp PROPERTIES COMPILE_OPTIONS "-Wno-array-bounds")
