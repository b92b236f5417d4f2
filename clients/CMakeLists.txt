# The client library (gRPC) and the `hazmap` CLI.
add_library(hazmap_client STATIC lib/client.cpp lib/ply.cpp)
add_library(hazmap::client ALIAS hazmap_client)
target_link_libraries(hazmap_client PUBLIC hazmap::proto hazmap::processing hazmap::storage
                                     PRIVATE hazmap::ingest)
hazmap_target_warnings(hazmap_client)

add_executable(hazmap cli/main.cpp cli/session_commands.cpp cli/map_query_commands.cpp cli/offline.cpp
  cli/label_queries.cpp cli/map_export.cpp
  cli/plan_commands.cpp cli/ihm_commands.cpp)
target_link_libraries(hazmap PRIVATE hazmap::client hazmap::ingest hazmap::sim hazmap::eval hazmap::pipeline TBB::tbb CLI11::CLI11
                                     nlohmann_json::nlohmann_json)
hazmap_target_warnings(hazmap)

# The cutting-plan client: a plan file in, a go/no-go report out.
add_executable(hazmap-cutplan cutplan/main.cpp)
target_link_libraries(hazmap-cutplan PRIVATE hazmap::client CLI11::CLI11 nlohmann_json::nlohmann_json)
hazmap_target_warnings(hazmap-cutplan)
