#!/usr/bin/env bash
# The whole test suite: set up, build, then every GoogleTest case through CTest
# (the fuzz corpora's replays, FuzzCorpus.*, among them).
# Tests that need ../shared (official weights, Sintel/FlyingChairs frames) or
# Debian's torch skip with a message when those are absent.
# Extra arguments go to ctest, e.g. `bash scripts/test.sh -R Raft`.
# SHUTTERSCOPE_SANITIZERS=1 adds the sanitizer run afterwards
# (scripts/test_sanitizers.sh: part of the suite again, built with
# AddressSanitizer and UndefinedBehaviorSanitizer in build-asan). It is not
# on by default: its build alone took longer than CI's remaining ~10 min of
# budget here (docs/ROBUSTNESS.md, "Cost").
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
BUILD_DIR=${SHUTTERSCOPE_BUILD_DIR:-build}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
ctest --test-dir "$BUILD_DIR" --output-on-failure -j1 "$@"
if [ "${SHUTTERSCOPE_SANITIZERS:-0}" = 1 ]; then
  bash scripts/test_sanitizers.sh
fi
