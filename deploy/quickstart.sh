#!/usr/bin/env bash
# The README's main job: install what is missing, build, start hazmapd on the
# embedded default (SQLite + a local data directory), upload a session, follow
# its processing with a progress bar, and print what is now in the map.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${HAZMAP_BUILD_DIR:-$root/build}
work=${HAZMAP_DEMO_DIR:-$root/demo}

"$root/deploy/setup.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo
cmake --build "$build" -j"$(nproc)"

mkdir -p "$work"
rm -rf "$work/data" "$work/session" "$work/port"
# A real recording when the shared data sets are beside the checkout, else the hand-made sample.
balm="$root/../shared/data/balm_realworld"
if [ -f "$balm/alidarPose.csv" ]; then
  "$build/bin/hazmap" import balm "$balm" --out "$work/session"
else
  "$build/bin/hazmap" sample --out "$work/session"
fi

"$build/bin/hazmapd" --data-dir "$work/data" --listen 127.0.0.1:0 --insecure-no-auth \
  --port-file "$work/port" 2> "$work/hazmapd.log" &
pid=$!
trap 'kill $pid 2>/dev/null; wait $pid 2>/dev/null || true' EXIT
for _ in $(seq 100); do [ -s "$work/port" ] && break; sleep 0.1; done
export HAZMAP_SERVER="127.0.0.1:$(cat "$work/port")"

"$build/bin/hazmap" health
"$build/bin/hazmap" upload "$work/session" --wait
echo
echo "Sessions now in the map:"
"$build/bin/hazmap" sessions list
session=$("$build/bin/hazmap" sessions list --json |
  python3 -c 'import json,sys; print(json.load(sys.stdin)["sessions"][-1]["session_id"])')
"$build/bin/hazmap" query points --session "$session" --box -5 -5 -2 5 5 3 --out "$work/points.ply"
echo "Open $work/points.ply in CloudCompare or MeshLab; server log: $work/hazmapd.log"
