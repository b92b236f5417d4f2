#!/usr/bin/env bash
# Installs every Debian package that hazmap's build, tests and clients need,
# and the JavaScript client's npm packages (clients/js, pinned by its
# package-lock.json). Idempotent and non-interactive; safe to run again. Needs
# root (or sudo) for apt.
set -euo pipefail

packages=(
  # toolchain
  build-essential cmake pkg-config ccache git
  # RPC and wire format
  libgrpc++-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc
  # storage
  libsqlite3-dev sqlite3 libopenvdb-dev libtbb-dev libblosc-dev libboost-iostreams-dev
  # processing and ingest
  libeigen3-dev libpcl-dev libopencv-dev
  # benchmarks only (HAZMAP_BUILD_BENCH=ON): the reference implementations
  libopen3d-dev
  # the planning issue's Delaunay reference (benchmark and its test)
  libcgal-dev
  # utilities
  nlohmann-json3-dev libspdlog-dev libcli11-dev libssl-dev
  # tests: GoogleTest, the Python gRPC client, openssl for test TLS certificates
  libgtest-dev libgmock-dev python3 python3-grpcio python3-protobuf openssl
  # the JavaScript client (clients/js) and its test; npm itself below
  nodejs
)

as_root() {
  if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi
}

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

# Debian's npm, unless node came with its own (NodeSource's nodejs bundles it
# and conflicts with Debian's npm package).
command -v npm >/dev/null 2>&1 || dpkg-query -W -f='${Status}' npm 2>/dev/null |
  grep -q "install ok installed" || missing+=(npm)

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages already installed"
else
  echo "setup: installing ${#missing[@]} packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  as_root apt-get update -q
  as_root apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# npm ci again only when the lock file changed since the last install.
js=$(cd "$(dirname "$0")/../clients/js" && pwd)
stamp="$js/node_modules/.hazmap-installed"
lock_sum=$(sha256sum "$js/package-lock.json" | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$lock_sum" ]; then
  echo "setup: npm ci in clients/js"
  (cd "$js" && npm ci --no-audit --no-fund --loglevel=error)
  echo "$lock_sum" >"$stamp"
fi
echo "setup: done"
