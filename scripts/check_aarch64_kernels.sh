#!/usr/bin/env bash
# Compiles every kernel source for AArch64 with clang (no cross toolchain or
# sysroot needed): the per-ISA sources once as the NEON copy and once as the
# scalar copy, the baseline sources (dispatch, references, packing) with both
# copies declared built, as `cmake` would on an aarch64 host. Object code is
# generated (-c), so the NEON intrinsics are type-checked and lowered; nothing
# is linked or run (no aarch64 libraries or emulator here).
#
# The host's x86-64 glibc/libstdc++ headers stand in for an aarch64 sysroot,
# with two shims for the only x86-specific bits they trip on (gnu/stubs.h
# picking the 32-bit stubs, bits/wordsize.h a 32-bit word), so this checks our
# code, not a faithful aarch64 libc.
#   usage: scripts/check_aarch64_kernels.sh [CLANG]   (default clang++)
#   exits 77 (ctest: skipped) when CLANG is not installed; any compile error fails.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cxx="${1:-clang++}"
if ! command -v "$cxx" >/dev/null; then
  echo "check_aarch64_kernels: SKIPPED: $cxx not found, so the NEON kernels' aarch64 compile is not checked" \
       "(apt-get install clang llvm libomp-dev)" >&2
  exit 77
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/shim/gnu" "$tmp/shim/bits"
: > "$tmp/shim/gnu/stubs.h"
printf '#define __WORDSIZE 64\n#define __WORDSIZE_TIME64_COMPAT32 1\n#define __SYSCALL_WORDSIZE 64\n' > "$tmp/shim/bits/wordsize.h"
gxx="$(ls -d /usr/include/c++/* | sort -V | tail -1)"
ver="$(basename "$gxx")"
flags=(--target=aarch64-linux-gnu -std=c++17 -O2 -c -Wall -Wextra -Wno-unused-parameter -Werror -fopenmp
       -I"$root" -isystem "$tmp/shim" -isystem "$gxx" -isystem "/usr/include/x86_64-linux-gnu/c++/$ver"
       -isystem /usr/include -isystem /usr/include/x86_64-linux-gnu)
n=0
for src in "$root"/kernels/*.cpp; do
  name="$(basename "$src" .cpp)"
  if [[ "$name" == *_isa ]]; then
    for isa in NEON SCALAR; do
      "$cxx" "${flags[@]}" -DSS_KERNEL_ISA_$isa "$src" -o "$tmp/$name.$isa.o"
      n=$((n + 1))
    done
  else
    "$cxx" "${flags[@]}" -DSS_BUILT_ISA_NEON=1 "$src" -o "$tmp/$name.o"
    n=$((n + 1))
  fi
done
echo "check_aarch64_kernels: $n aarch64 objects compiled with $("$cxx" --version | head -1)"
# The NEON copy really holds NEON code: the micro-kernel's vector multiply-adds.
if command -v llvm-objdump >/dev/null; then
  fmla=$(llvm-objdump -d "$tmp/gemm_isa.NEON.o" | grep -c 'fmla' || true)
  echo "check_aarch64_kernels: the NEON GEMM object has $fmla fmla instructions"
  [[ "$fmla" -gt 0 ]]
else
  echo "check_aarch64_kernels: llvm-objdump not found: the NEON GEMM's fmla instructions were not counted (apt-get install llvm)"
fi
