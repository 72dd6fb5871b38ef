#!/usr/bin/env bash
# Installs, builds (tools/setup.sh, with the optional packages the tests use: Blender) and runs
# the whole test suite with CTest.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh --with-optional
ctest --test-dir build --output-on-failure -j "$(nproc)" "$@"
