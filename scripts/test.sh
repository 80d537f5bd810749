#!/usr/bin/env bash
# The whole test suite: set up, build, then every GoogleTest case through CTest.
# Tests that need ../shared (official weights, Sintel/FlyingChairs frames) or
# Debian's torch skip with a message when those are absent.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
BUILD_DIR=${SHUTTERSCOPE_BUILD_DIR:-build}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
ctest --test-dir "$BUILD_DIR" --output-on-failure -j1 "$@"
