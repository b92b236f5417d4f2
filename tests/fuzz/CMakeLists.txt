# libFuzzer targets (clang only), in a build directory of their own:
#   cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ -DHAZMAP_BUILD_FUZZ=ON -DHAZMAP_BUILD_TESTS=OFF
#   cmake --build build-fuzz --target hazmap-fuzz-session-readers
#   tests/fuzz/run.sh build-fuzz/bin/hazmap-fuzz-session-readers build/bin/hazmap 600
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "HAZMAP_BUILD_FUZZ needs clang for libFuzzer: -DCMAKE_CXX_COMPILER=clang++")
endif()
set(sanitizers -fsanitize=address,undefined -fno-sanitize-recover=undefined)
# Coverage where the readers are: ingest, and processing for the IHM locations.
foreach(lib hazmap_ingest hazmap_processing)
  target_compile_options(${lib} PRIVATE -fsanitize=fuzzer-no-link ${sanitizers})
endforeach()
add_executable(hazmap-fuzz-session-readers session_readers_fuzz.cpp)
target_link_libraries(hazmap-fuzz-session-readers PRIVATE hazmap::ingest)
target_compile_options(hazmap-fuzz-session-readers PRIVATE -fsanitize=fuzzer ${sanitizers})
target_link_options(hazmap-fuzz-session-readers PRIVATE -fsanitize=fuzzer ${sanitizers})
hazmap_target_warnings(hazmap-fuzz-session-readers)
