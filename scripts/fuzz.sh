#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, AddressSanitizer + UndefinedBehavior-
# Sanitizer, into build-fuzz) and runs them one after the other, each for
# SECONDS (default 300) on its committed corpus (tests/fuzz/corpus/<target>),
# at low priority. New inputs that grow coverage go to build-fuzz/corpus/
# <target> (not committed). libFuzzer runs in fork mode and goes on after a
# crash, a timeout or an out-of-memory input, so one run finds all it can:
# each finding's input is left in build-fuzz/artifacts/ (<target>-crash-*,
# -timeout-*, -oom-*), and the run exits non-zero when there is one. The last
# status line of each log (executions, coverage, findings) is what
# docs/ROBUSTNESS.md records.
#   usage: scripts/fuzz.sh [SECONDS] [TARGET...]   (targets: weights flo frames cli)
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-300}
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(weights flo frames cli)
command -v clang++ >/dev/null || { echo "fuzz: clang++ not found (scripts/setup.sh installs it)" >&2; exit 77; }
dir=build-fuzz
if [ ! -f "$dir/CMakeCache.txt" ]; then
  CC=clang CXX=clang++ cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -g" \
    -DSHUTTERSCOPE_FUZZ=ON -DSHUTTERSCOPE_BUILD_BENCH=OFF >/dev/null
fi
# The frames target decodes non-PNG images through the OpenCV module
# (estimator/input/media.h), which the build writes to its root.
cmake --build "$dir" -j"$(nproc)" --target "${targets[@]/#/fuzz_}" shutterscope_imgcodecs
export SHUTTERSCOPE_MODULE_DIR="$PWD/$dir"
mkdir -p "$dir/artifacts"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1}
status=0
for t in "${targets[@]}"; do
  mkdir -p "$dir/corpus/$t"
  echo "fuzz: $t for ${secs} s (log: $dir/fuzz_$t.log)"
  # One worker process at a time (-fork=1); -rss_limit_mb/-malloc_limit_mb:
  # an input that makes a reader ask for more than 2 GiB is a finding
  # (docs/ROBUSTNESS.md), not a pass; -timeout: one input taking 30 s is too.
  before=$(ls "$dir/artifacts" | grep -c "^$t-" || true)
  nice -n 10 "$dir/tests/fuzz/fuzz_$t" -fork=1 -ignore_crashes=1 -ignore_ooms=1 -ignore_timeouts=1 \
    -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb=2048 -timeout=30 \
    -artifact_prefix="$dir/artifacts/$t-" "$dir/corpus/$t" "tests/fuzz/corpus/$t" >"$dir/fuzz_$t.log" 2>&1 || true
  grep -E '^#[0-9]+: cov' "$dir/fuzz_$t.log" | tail -n 1
  after=$(ls "$dir/artifacts" | grep -c "^$t-" || true)
  if [ "$after" -gt "$before" ]; then
    echo "fuzz: $t: $((after - before)) new finding(s) in $dir/artifacts/ (replay one: $dir/tests/fuzz/fuzz_$t FILE)" >&2
    status=1
  fi
done
exit $status
