#!/usr/bin/env bash
# The README's test command: install what is missing, build with tests, run them all.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${HAZMAP_BUILD_DIR:-$root/build}

"$root/deploy/setup.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHAZMAP_BUILD_TESTS=ON
cmake --build "$build" -j"$(nproc)"
ctest --test-dir "$build" --output-on-failure -j2
