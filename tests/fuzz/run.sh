#!/usr/bin/env bash
# Fuzzes the session readers for SECONDS (default 600): seeds from a sample and
# a simulated session, each file behind the byte that picks its reader, then
# libFuzzer. A finding is written to WORK_DIR/crashes/ and ends the run with its
# input and stack; reproduce it with `FUZZER WORK_DIR/crashes/crash-...`.
#   tests/fuzz/run.sh FUZZER HAZMAP_CLI [SECONDS] [WORK_DIR]
set -euo pipefail
fuzzer=$(realpath "$1")
cli=$(realpath "$2")
seconds=${3:-600}
work=${4:-$(mktemp -d)}
mkdir -p "$work/corpus" "$work/crashes"

if [ ! -d "$work/sim" ]; then
  "$cli" sample --out "$work/sample" --frames 2 >/dev/null
  "$cli" simulate --preset tiny --seed 1 --frames 20 --out "$work/sim" >/dev/null
fi
# seed SELECTOR FILE: the reader's number (session_readers_fuzz.cpp), then the first 4 KiB.
seed() {
  { printf "\\x$(printf %02x "$1")"; head -c 4096 "$2"; } >"$work/corpus/seed-$1-$(basename "$2")"
}
s=$work/sim
seed 0 "$s/session.json"
for k in 1 2 6 7; do seed $k "$s/calibration.json"; done
seed 3 "$s/trajectory.txt"
seed 4 "$s/imu.csv"
seed 5 "$s/gas.csv"
seed 8 "$s/ihm/ihm.csv"
seed 10 "$s/ihm/ship.json"
seed 11 "$(ls "$work/sample/lidar/"*.pcd | head -1)"  # cut short: the header checks
printf '\x0bVERSION 0.7\nFIELDS x y z intensity t\nSIZE 4 4 4 4 4\nTYPE F F F F F\nCOUNT 1 1 1 1 1
WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3 10 0.01\n4 5 6 20 0.02\n' \
  >"$work/corpus/seed-11-ascii"
n=0
for loc in "Engine room, tank top, Fr. 8-11, PS" "Cabin P2, 2nd deck, Fr. 21, port" \
  "between frames 5 and 9, TT" "E/R, deck 2, Fr. 3\xe2\x80\x937, centre"; do
  printf "\x0c$loc" >"$work/corpus/seed-12-$((n++))"
done
printf '\x0dlidar/000000.pcd' >"$work/corpus/seed-13-path"
seed 14 "$s/camera/000000.png"
seed 14 "$s/labels/000000.png"

cd "$work"
exec "$fuzzer" -max_total_time="$seconds" -max_len=8192 -timeout=10 -rss_limit_mb=4096 \
  -artifact_prefix=crashes/ -print_final_stats=1 corpus
