#!/usr/bin/env bash
# Runs the unit and golden tests of the layers below the estimator on
# AArch64, under user-mode emulation: the NEON copy of every optimized kernel
# (and the scalar copy) against its scalar reference, and nn/ and models/
# (layers, weight files, RAFT-small/large and the blur nets against their
# PyTorch golden fixtures in tests/data) on the NEON path.
# It cross-compiles, with Debian's aarch64-linux-gnu-g++, exactly what CMake
# builds on an aarch64 host for the kernels (kernels/*_isa.cpp once as the
# NEON copy and once as the scalar copy, the baseline sources with both
# declared built), nn/ and models/, GoogleTest from /usr/src/googletest, and
# the test files that need nothing above models/; links them statically
# (HDF5 from Debian's arm64 packages, unpacked by scripts/aarch64_sysroot.sh)
# and runs the result with qemu-aarch64. Emulated timings mean nothing: this
# is for correctness only.
# Left out, and why: the estimator and CLI tests need OpenCV for arm64, whose
# imgcodecs drags GDAL & co. (hundreds of arm64 packages); the kernels, the
# networks and their golden checks are where the architecture matters.
# SS_AARCH64_SUITE picks the set:
#   ci (the default: what ctest and CI run): all of the above except the
#     cases listed in ci_skip below, which repeat on more data what the kept
#     cases already check on the NEON path (RAFT-large's golden runs on top
#     of RAFT-small's, thread and pair-order properties of the whole model
#     on top of the kernels' own 1/2/3-thread sweeps): 194 cases in 367 s
#     against the full set's 206 in 1192 s, emulated on the 2-core VM at a
#     load of 4-5 (README, "Build options").
#   full: every case.
#   kernels: the kernel tests only (no arm64 HDF5 needed).
# Without the arm64 HDF5 (no root, offline) ci and full fall back to the
# kernel tests and say so. The one case that runs the CLI, which is not
# cross-built, is left out of every set.
#   usage: scripts/test_aarch64_qemu.sh [OUT_DIR] [-- GTEST_ARGS...]
#   needs: g++-aarch64-linux-gnu, qemu-user, googletest (Debian packages);
#   exits 77 (ctest: skipped) when one is missing.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$(mktemp -d)}"
shift || true
[[ "${1:-}" == "--" ]] && shift
cxx=aarch64-linux-gnu-g++
for tool in "$cxx" qemu-aarch64; do
  command -v "$tool" >/dev/null || { echo "test_aarch64_qemu: $tool not found (apt-get install g++-aarch64-linux-gnu qemu-user)" >&2; exit 77; }
done
gtest_src=/usr/src/googletest/googletest
[[ -f "$gtest_src/src/gtest-all.cc" ]] || { echo "test_aarch64_qemu: $gtest_src missing (apt-get install googletest)" >&2; exit 77; }
mkdir -p "$out/obj"
rm -f "$out/compile_failed"
flags=(-std=gnu++17 -O2 -fopenmp -fno-math-errno -Wall -Wextra -Wno-unused-parameter -I"$root")
compile() {  # compile SRC OBJ EXTRA_FLAGS...: only when the object is older than the source
  local src="$1" obj="$2"
  shift 2
  if [[ ! -f "$obj" || "$src" -nt "$obj" ]] || find "$root/core" "$root/kernels" "$root/nn" "$root/models" "$root/tests" -name '*.h' -newer "$obj" | grep -q .; then
    # At most one compiler per core: the nn/ and models/ sets start ~40.
    # A failure is recorded in a file: `wait -n` reaps jobs without keeping
    # their status for the final check.
    while (( $(jobs -rp | wc -l) >= $(nproc) )); do wait -n || true; done
    { "$cxx" "${flags[@]}" "$@" -c "$src" -o "$obj" || { rm -f "$obj"; echo "$src" >>"$out/compile_failed"; }; } &
  fi
  objs+=("$obj")
}
objs=()
for src in "$root"/kernels/*.cpp; do
  name="$(basename "$src" .cpp)"
  if [[ "$name" == *_isa ]]; then
    compile "$src" "$out/obj/$name.neon.o" -DSS_KERNEL_ISA_NEON
    compile "$src" "$out/obj/$name.scalar.o" -DSS_KERNEL_ISA_SCALAR
  else
    compile "$src" "$out/obj/$name.o" -DSS_BUILT_ISA_NEON=1 -DSS_BUILT_ISA_SCALAR=1
  fi
done
tests=(test_kernels_conv test_kernels_corr test_kernels_sampling test_blur_kernels test_kernels_gemm test_kernels_contracts)
# nn/ and models/ with their tests, when the arm64 HDF5 can be had.
sysroot="${SS_AARCH64_SYSROOT:-$out/sysroot}"
hdf5_inc="$sysroot/usr/include/hdf5/serial"
links=()
suite="${SS_AARCH64_SUITE:-ci}"
case "$suite" in ci|full|kernels) ;; *) echo "test_aarch64_qemu: SS_AARCH64_SUITE=$suite: expected ci, full or kernels" >&2; exit 2 ;; esac
skip='KernelsIsa.EnvironmentChoosesLowersAndRejects'
ci_skip='RaftGolden.Large*:RaftGolden.AlternateEqualsAllPairsOnFixture:RaftGolden.SmallReference*'
ci_skip+=':RaftModel.FlowDoesNotDependOnThePreviousPair:RaftModel.ConsecutivePairsReuseTheSecondImagesFeaturesExactly'
ci_skip+=':RaftModel.OneAndTwoThreadsAgree:BlurNet.TiledEqualsWholeFrame:BlurNetTraining.*'
if [[ "$suite" != kernels ]] && bash "$root/scripts/aarch64_sysroot.sh" "$sysroot" && [[ -f "$hdf5_inc/hdf5.h" ]]; then
  flags+=(-isystem "$hdf5_inc" -DSS_SOURCE_DIR="\"$root\"" -DSS_BUILD_DIR="\"$out\"" -DSS_CLI_PATH="\"/nonexistent\"")
  for src in "$root"/nn/*.cpp "$root"/models/*.cpp "$root"/tests/test_env.cpp "$root"/tests/golden.cpp; do
    rel="${src#"$root"/}"
    compile "$src" "$out/obj/${rel//\//_}.o"
  done
  tests+=(test_nn_core test_heap test_raft_layers test_raft_golden test_blur_net test_model_registry test_kernels_isa)
  lib="$sysroot/usr/lib/aarch64-linux-gnu"
  links=("$lib/libhdf5_serial.a" "$lib/libsz.a" "$lib/libaec.a" "$lib/libz.a" -ldl)
else
  [[ "$suite" == kernels ]] || echo "test_aarch64_qemu: no arm64 HDF5 in $sysroot: the kernel tests only (SS_AARCH64_SUITE=$suite asks for nn/, models/ and the golden tests too)" >&2
  suite=kernels
fi
# The Eigen references are headers only, for any target: the NEON copy is checked against them too.
eigen_inc=/usr/include/eigen3
if [[ -f "$eigen_inc/Eigen/Core" ]]; then
  tests+=(test_kernels_eigen)
else
  echo "test_aarch64_qemu: $eigen_inc missing (apt-get install libeigen3-dev): test_kernels_eigen left out" >&2
fi
for t in "${tests[@]}"; do compile "$root/tests/$t.cpp" "$out/obj/$t.o" -isystem "$gtest_src/include" -isystem "$eigen_inc"; done
compile "$gtest_src/src/gtest-all.cc" "$out/obj/gtest-all.o" -isystem "$gtest_src/include" -I"$gtest_src" -w
compile "$gtest_src/src/gtest_main.cc" "$out/obj/gtest_main.o" -isystem "$gtest_src/include" -w
wait
if [[ -s "$out/compile_failed" ]]; then
  echo "test_aarch64_qemu: cross-compiling failed: $(tr '\n' ' ' <"$out/compile_failed")" >&2
  exit 1
fi
"$cxx" -static -fopenmp "${objs[@]}" -o "$out/ss_kernel_tests_aarch64" "${links[@]}" -lpthread
echo "test_aarch64_qemu: built $out/ss_kernel_tests_aarch64 ($(file -b "$out/ss_kernel_tests_aarch64" | cut -d, -f1-2))"
# The NEON copy must be what runs: the ISA-parameterised tests name it, and a
# skipped NEON case would mean the emulated CPU lacks Advanced SIMD.
# The set's exclusions go in GTEST_FILTER, which a --gtest_filter among the
# arguments overrides.
filter="-$skip"
[[ "$suite" == ci ]] && filter+=":$ci_skip"
echo "test_aarch64_qemu: set $suite (GTEST_FILTER=$filter)"
GTEST_FILTER="$filter" OMP_NUM_THREADS=2 qemu-aarch64 "$out/ss_kernel_tests_aarch64" "$@" | tee "$out/log.txt"
if grep -q "_neon" "$out/log.txt" && ! grep -q "SKIPPED.*_neon" "$out/log.txt"; then
  echo "test_aarch64_qemu: NEON kernel cases ran: $(grep -c '^\[       OK \].*_neon' "$out/log.txt")"
else
  echo "test_aarch64_qemu: no NEON case ran" >&2
  exit 1
fi
