#!/usr/bin/env bash
# The whole test suite: set up, build, then every GoogleTest case through CTest
# (the fuzz corpora's replays, FuzzCorpus.*, among them).
# Tests that need ../shared (official weights, Sintel/FlyingChairs frames) or
# Debian's torch skip with a message when those are absent.
# Extra arguments go to ctest, e.g. `bash scripts/test.sh -R Raft`.
# Then the sanitizer run (scripts/test_sanitizers.sh: part of the suite
# again, built with AddressSanitizer and UndefinedBehaviorSanitizer in
# build-asan): its "ci" set by default, about 8 minutes on the 2-core VM
# with its build (docs/ROBUSTNESS.md, "Cost"). SHUTTERSCOPE_SANITIZERS=unit
# runs the larger set instead (about 25 minutes more), =0 skips it, and so
# do extra ctest arguments unless SHUTTERSCOPE_SANITIZERS is set.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
BUILD_DIR=${SHUTTERSCOPE_BUILD_DIR:-build}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
ctest --test-dir "$BUILD_DIR" --output-on-failure -j1 "$@"
# The container image of docs/SCALING.md: built where docker works, else skipped with the reason.
if [ $# -eq 0 ]; then bash scripts/check-docker-image.sh; fi
# With ctest arguments (a part of the suite, by hand) the default is to skip it.
sanitizers=${SHUTTERSCOPE_SANITIZERS:-ci}
[ $# -gt 0 ] && [ -z "${SHUTTERSCOPE_SANITIZERS:-}" ] && sanitizers=0
case "$sanitizers" in
  0) echo "test: sanitizer run skipped (SHUTTERSCOPE_SANITIZERS=0, or ctest arguments given)" ;;
  ci|unit) SS_SANITIZER_SET=$sanitizers bash scripts/test_sanitizers.sh ;;
  *) echo "test: SHUTTERSCOPE_SANITIZERS=$SHUTTERSCOPE_SANITIZERS: expected ci, unit or 0" >&2; exit 2 ;;
esac
