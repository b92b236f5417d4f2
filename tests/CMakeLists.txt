find_package(GTest REQUIRED)
include(GoogleTest)

add_library(hazmap_test_support STATIC support/test_support.cpp)
target_link_libraries(hazmap_test_support PUBLIC hazmap::ingest)
target_compile_definitions(hazmap_test_support PUBLIC
  HAZMAP_DATA_DIR="${HAZMAP_DATA_DIR}"
  HAZMAPD_PATH="$<TARGET_FILE:hazmapd>"
  HAZMAP_CLI_PATH="$<TARGET_FILE:hazmap>"
  HAZMAP_EXAMPLE_CONFIG="${PROJECT_SOURCE_DIR}/deploy/hazmapd.example.json")
hazmap_target_warnings(hazmap_test_support)

function(hazmap_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE hazmap_test_support GTest::gtest_main)
  hazmap_target_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

hazmap_test(processing_test unit/processing_test.cpp)
target_link_libraries(processing_test PRIVATE hazmap::processing)
hazmap_test(storage_test unit/storage_test.cpp)
target_link_libraries(storage_test PRIVATE hazmap::storage hazmap::storage_vdb SQLite::SQLite3)
hazmap_test(ingest_test unit/ingest_test.cpp)
hazmap_test(auth_test unit/auth_test.cpp)
target_link_libraries(auth_test PRIVATE hazmap::server)

hazmap_test(server_test integration/server_test.cpp)
target_link_libraries(server_test PRIVATE hazmap::client hazmap::pipeline hazmap::sim SQLite::SQLite3
  nlohmann_json::nlohmann_json)
add_dependencies(server_test hazmapd hazmap hazmap-cutplan)

# The API from a client that is not C++: Debian's python3-grpcio.
add_test(NAME python_client
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/integration/python_client_test.py
    --hazmapd $<TARGET_FILE:hazmapd> --hazmap $<TARGET_FILE:hazmap> --stubs ${CMAKE_BINARY_DIR}/python)
set_tests_properties(python_client PROPERTIES TIMEOUT 300)
# And from Node.js: clients/js with @grpc/grpc-js from npm (deploy/setup.sh runs npm ci).
find_program(NODE_EXECUTABLE NAMES node nodejs)
if(NODE_EXECUTABLE)
  add_test(NAME js_client
    COMMAND ${NODE_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/integration/js_client_test.js
      --hazmapd $<TARGET_FILE:hazmapd> --hazmap $<TARGET_FILE:hazmap>
      --client-dir ${PROJECT_SOURCE_DIR}/clients/js)
  set_tests_properties(js_client PROPERTIES TIMEOUT 300)
else()
  message(WARNING "js_client test left out: no node on PATH (deploy/setup.sh installs nodejs)")
endif()

hazmap_test(sim_test unit/sim_test.cpp)
target_link_libraries(sim_test PRIVATE hazmap::sim)
hazmap_test(eval_test unit/eval_test.cpp)
target_link_libraries(eval_test PRIVATE hazmap::eval hazmap::pipeline)
hazmap_test(reconstruction_test unit/reconstruction_test.cpp)
target_link_libraries(reconstruction_test PRIVATE hazmap::processing hazmap::sim)
hazmap_test(visibility_test unit/visibility_test.cpp)
target_link_libraries(visibility_test PRIVATE hazmap::processing hazmap::sim)
hazmap_test(gas_test unit/gas_test.cpp)
target_link_libraries(gas_test PRIVATE hazmap::pipeline hazmap::sim opencv_core opencv_imgcodecs)
target_include_directories(gas_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
hazmap_test(fusion_test unit/fusion_test.cpp)
target_link_libraries(fusion_test PRIVATE hazmap::processing hazmap::sim)
hazmap_test(label_test unit/label_test.cpp)
target_link_libraries(label_test PRIVATE hazmap::processing hazmap::storage_vdb)
# Planning: the Delaunay triangulation against CGAL (header-only, one translation unit).
find_package(CGAL REQUIRED)
hazmap_test(delaunay_test unit/delaunay_test.cpp)
target_link_libraries(delaunay_test PRIVATE hazmap::processing CGAL::CGAL)
hazmap_test(planning_test unit/planning_test.cpp)
target_link_libraries(planning_test PRIVATE hazmap::processing)
hazmap_test(collision_test unit/collision_test.cpp)
target_link_libraries(collision_test PRIVATE hazmap::processing)
hazmap_test(ihm_test unit/ihm_test.cpp)
target_link_libraries(ihm_test PRIVATE hazmap::processing hazmap::ingest)
