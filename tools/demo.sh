#!/usr/bin/env bash
# Installs, builds (tools/setup.sh) and runs the main job on the bundled synthetic capture.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
build/bin/mocap demo "$@"
