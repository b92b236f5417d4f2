# hazmap-bench: figures side by side with reference libraries, measured in the
# same run. The only target that links Open3D.
find_package(Open3D CONFIG REQUIRED)
add_executable(hazmap-bench main.cpp visibility_bench.cpp)
target_link_libraries(hazmap-bench PRIVATE
  hazmap::pipeline hazmap::sim hazmap::client Open3D::Open3D TBB::tbb CLI11::CLI11
  nlohmann_json::nlohmann_json)
hazmap_target_warnings(hazmap-bench)
