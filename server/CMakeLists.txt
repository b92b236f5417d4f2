# hazmapd. The core (core, job_queue, auth, config) is RPC-free; services.cpp
# and grpc_status.cpp translate to gRPC.
add_library(hazmap_server STATIC
  auth.cpp config.cpp core.cpp core_planning.cpp core_ihm.cpp job_queue.cpp rpc_support.cpp planning_service.cpp hazard_service.cpp log.cpp grpc_status.cpp services.cpp)
add_library(hazmap::server ALIAS hazmap_server)
target_link_libraries(hazmap_server
  PUBLIC hazmap::pipeline hazmap::proto
  PRIVATE nlohmann_json::nlohmann_json spdlog::spdlog)
hazmap_target_warnings(hazmap_server)

add_executable(hazmapd main.cpp)
target_link_libraries(hazmapd PRIVATE hazmap::server CLI11::CLI11 gRPC::grpc++_reflection TBB::tbb)
hazmap_target_warnings(hazmapd)
