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
# Two sets (docs/ROBUSTNESS.md, "Cost"):
#   unit (the default by hand): the whole list above, ss_tests built from
#     every test file: 339 tests, 18 min of tests on the 2-core VM;
#   ci (what scripts/test.sh, hence .ci/run, runs): ss_tests built from the
#     files in ci_files only, the code that reads untrusted input or writes
#     through raw pointers: tensors, arena, weight store and layers, the
#     kernels' scratch and bounds contracts, the estimator's method, the
#     flow-guided source and its blur-length chain, tamper's segmentation,
#     the flow CLI's error paths, the robustness regressions, SHA-256, and
#     the weight reader's child process, the pictures' canvas (it hands raw
#     pixel buffers to OpenCV), and every fuzz corpus: 100 tests,
#     about 3.5 min after a build of about 5
#     from scratch (measured: docs/ROBUSTNESS.md, "Cost").
#   usage: scripts/test_sanitizers.sh [CTEST_ARGS...]
#   env:   SHUTTERSCOPE_ASAN_DIR (default build-asan), SS_SANITIZER_SET (unit|ci)
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${SHUTTERSCOPE_ASAN_DIR:-build-asan}
set_name=${SS_SANITIZER_SET:-unit}
ci_files='test_nn_core;test_robustness;test_kernels_contracts;test_estimator_method;test_tamper;test_cli_flow'
ci_files+=';test_blur_length;test_sha256;test_child_process;test_canvas;test_gpmf;test_output_faults'
case "$set_name" in
  unit) test_files='' ;;
  ci) test_files=$ci_files ;;
  *) echo "test_sanitizers: SS_SANITIZER_SET=$set_name: expected unit or ci" >&2; exit 2 ;;
esac
start=$(date +%s)
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" \
  -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -g" -DSHUTTERSCOPE_SANITIZE=address,undefined \
  -DSHUTTERSCOPE_BUILD_BENCH=OFF -DSHUTTERSCOPE_TEST_FILES="$test_files" >/dev/null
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
include+='|CliFlow|CliEstimate|BlurCli|Robustness|FuzzCorpus|ChildProcess|Hdf5LibraryFaults|Canvas'
# Whole-network and binary checks (see above), and the CLI cases that run the
# full networks end to end.
# HeapPolicy measures glibc malloc's reuse of freed blocks, which ASan's own
# allocator replaces; OutputPins compares fingerprints of -O3 builds.
exclude='KernelIsaIsolation|KernelsCompileForAarch64|TestsOnAarch64Emulated|EndToEnd|MatchingTorch'
exclude+='|ReferenceAlternateAndProfile|CorrBudgetSwitches|OpenCvSampleVideos|StaticScene|HeapPolicy|OutputPins'
# ci: tamper's two end-to-end clips run the whole pipeline for minutes
# under ASan; the segmentation's own tests and TamperCli's error paths stay.
# BlurLengthGolden runs the blur-length chain from pixels on random weights.
if [[ "$set_name" == ci ]]; then
  exclude+='|TamperCli.Middle'
  include+='|BlurLengthGolden|Sha256'
  # The GPMF reader parses camera files byte by byte; the output policy's
  # batch and interrupt table run in process (the harness's CLI cases preload
  # a shim, which GCC's ASan runtime refuses to follow).
  include+='|GpmfKlv|GpmfMp4|GpmfReport|OutputPolicy[.]'
fi
ctest --test-dir "$dir" --output-on-failure -j1 -R "$include" -E "$exclude" "$@"
end=$(date +%s)
echo "test_sanitizers: set $set_name, build $((built - start)) s, tests $((end - built)) s"
