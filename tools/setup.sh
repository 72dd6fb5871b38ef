#!/usr/bin/env bash
# Installs everything mocap needs on Debian 12, then configures and builds it (build/).
#   tools/setup.sh                 install + Release build
#   BUILD_TYPE=Debug tools/setup.sh
#   tools/setup.sh --with-optional also tools/debian-packages-optional.txt (Blender, for tests)
# Packages come from tools/debian-packages.txt; the glTF validator from the npm registry.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

lists=(tools/debian-packages.txt)
if [ "${1:-}" = "--with-optional" ]; then lists+=(tools/debian-packages-optional.txt); fi
mapfile -t packages < <(cat "${lists[@]}" | grep -v '^\s*#' | sed '/^\s*$/d')
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${#missing[@]} Debian packages: ${missing[*]}"
  as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# The Khronos glTF validator (npm package gltf-validator), used by the export tests.
if command -v npm >/dev/null 2>&1; then
  if [ ! -d tools/gltf-validator/node_modules/gltf-validator ] && [ -f tools/gltf-validator/package.json ]; then
    echo "setup: installing the glTF validator (npm)"
    npm ci --prefix tools/gltf-validator --no-audit --no-fund --loglevel=error ||
      echo "setup: warning: could not install the glTF validator; its tests will be skipped"
  fi
else
  echo "setup: npm not found; the glTF validator tests will be skipped"
fi

BUILD_TYPE=${BUILD_TYPE:-Release}
cmake -S "$ROOT" -B "$ROOT/build" -G Ninja -DCMAKE_BUILD_TYPE="$BUILD_TYPE" ${CMAKE_ARGS:-}
cmake --build "$ROOT/build" -j "$(nproc)"
echo "setup: built $ROOT/build/bin/mocap"
