# hazmapd. The core (core, uploads, map cache and queries, planning, hazards,
# job queue, auth, config, log) is RPC-free; the services, rpc_support.cpp and
# grpc_status.cpp translate to gRPC.
add_library(hazmap_server STATIC
  core.cpp uploads.cpp map_cache.cpp map_queries.cpp planning_queries.cpp hazards.cpp
  job_queue.cpp auth.cpp config.cpp log.cpp
  rpc_support.cpp grpc_status.cpp services.cpp planning_service.cpp hazard_service.cpp)
add_library(hazmap::server ALIAS hazmap_server)
target_link_libraries(hazmap_server
  PUBLIC hazmap::pipeline hazmap::proto
  PRIVATE nlohmann_json::nlohmann_json spdlog::spdlog)
hazmap_target_warnings(hazmap_server)

add_executable(hazmapd main.cpp)
target_link_libraries(hazmapd PRIVATE hazmap::server CLI11::CLI11 gRPC::grpc++_reflection TBB::tbb)
hazmap_target_warnings(hazmapd)
