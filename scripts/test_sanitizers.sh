#!/usr/bin/env bash
# The sanitizer run: builds shutterscope and the tests with AddressSanitizer
# and UndefinedBehaviorSanitizer (SHUTTERSCOPE_SANITIZE=address,undefined, -O1
# -g, into build-asan) and runs the part of the suite listed below under them:
# the unit tests of the kernels, nn (tensors, arena, layers, weight store),
# the models' layers on random weights, the estimator's method, synth, tamper,
# .flo and frame input, the CLI's error paths, and the fuzz corpora. Left out,
# to fit a few minutes: the golden/accuracy/end-to-end runs of the full
# networks (each minutes long at -O3; an order of magnitude more under
# ASan), the output pins (fingerprints of -O3 builds) and the checks of the
# binaries' instructions and of the aarch64 build. Any report fails the run:
# undefined behaviour aborts (-fno-sanitize-recover), ASan aborts on its
# first error, and LeakSanitizer fails a test that leaks at exit.
# `SHUTTERSCOPE_SANITIZERS=1 scripts/test.sh` runs it after the main suite
# (not by default in CI: docs/ROBUSTNESS.md, "Cost").
#   usage: scripts/test_sanitizers.sh [CTEST_ARGS...]
#   env:   SHUTTERSCOPE_ASAN_DIR (default build-asan)
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${SHUTTERSCOPE_ASAN_DIR:-build-asan}
start=$(date +%s)
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" \
  -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -g" -DSHUTTERSCOPE_SANITIZE=address,undefined \
  -DSHUTTERSCOPE_BUILD_BENCH=OFF >/dev/null
cmake --build "$dir" -j"$(nproc)" --target shutterscope ss_tests replay_weights replay_flo replay_frames replay_cli
built=$(date +%s)
# fast_unwind_on_malloc=0: full stacks for allocations, so that a leak inside
# a library OpenCV loads and unloads again still names the library that the
# suppressions (tests/sanitizers/lsan.supp: third-party leaks only) match.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0:strict_string_checks=1:detect_stack_use_after_return=1:fast_unwind_on_malloc=0}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/tests/sanitizers/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
include='Kernels|KernelIsa|EigenReference|NnArena|NnLayers|Arena|Tensor|WeightStore|WeightsRegistry|HeapPolicy'
include+='|RaftLayers|BlurLengthKernel|BlurKernels|EstimatorMethod|FlowGuided|AlphaGate|Synth|Tamper|Video|FlowViz'
include+='|CliFlow|CliEstimate|BlurCli|Robustness|FuzzCorpus'
# Whole-network and binary checks (see above), and the CLI cases that run the
# full networks end to end.
# HeapPolicy measures glibc malloc's reuse of freed blocks, which ASan's own
# allocator replaces; OutputPins compares fingerprints of -O3 builds.
exclude='KernelIsaIsolation|KernelsCompileForAarch64|TestsOnAarch64Emulated|EndToEnd|MatchingTorch'
exclude+='|ReferenceAlternateAndProfile|CorrBudgetSwitches|OpenCvSampleVideos|StaticScene|HeapPolicy|OutputPins'
ctest --test-dir "$dir" --output-on-failure -j1 -R "$include" -E "$exclude" "$@"
end=$(date +%s)
echo "test_sanitizers: build $((built - start)) s, tests $((end - built)) s"
