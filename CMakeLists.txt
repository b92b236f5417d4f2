cmake_minimum_required(VERSION 3.25)
project(hazmap VERSION 0.1.0 LANGUAGES CXX)

option(HAZMAP_BUILD_TESTS "Build the test suite" ON)
option(HAZMAP_BUILD_BENCH "Build the benchmark executables" OFF)
set(HAZMAP_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared/data"
    CACHE PATH "Real recordings used by tests and benchmarks (read-only)")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/bin")

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

list(APPEND CMAKE_MODULE_PATH "/usr/lib/x86_64-linux-gnu/cmake/OpenVDB")
find_package(Threads REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(OpenVDB REQUIRED)
find_package(TBB REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
# PCL: only pcl_common and pcl_io (PCD). Debian's PCLConfig.cmake drags in VTK, whose
# exported targets need MPI and clash with TBB's; the two libraries need neither.
find_path(PCL_INCLUDE_DIR pcl/io/pcd_io.h PATH_SUFFIXES pcl-1.13 REQUIRED)
find_library(PCL_COMMON_LIBRARY pcl_common REQUIRED)
find_library(PCL_IO_LIBRARY pcl_io REQUIRED)
add_library(hazmap_pcl INTERFACE)
add_library(hazmap::pcl ALIAS hazmap_pcl)
target_include_directories(hazmap_pcl SYSTEM INTERFACE ${PCL_INCLUDE_DIR})
target_link_libraries(hazmap_pcl INTERFACE ${PCL_IO_LIBRARY} ${PCL_COMMON_LIBRARY} Eigen3::Eigen)

# Warnings as errors on the project's own targets only.
function(hazmap_target_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Werror)
endfunction()

add_subdirectory(proto)
add_subdirectory(processing)
add_subdirectory(storage)
add_subdirectory(ingest)
add_subdirectory(pipeline)
add_subdirectory(sim)
add_subdirectory(server)
add_subdirectory(clients)

if(HAZMAP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
