// The target's vector intrinsics for the optimized kernels (private to
// kernels/): include this instead of <immintrin.h>/<arm_neon.h> directly so
// every kernel file sees the same headers and the same warning policy.
#pragma once
#include "kernels/isa_config.h"

#if SS_ISA_AVX512 || SS_ISA_AVX2
#include <immintrin.h>
#elif SS_ISA_NEON
#include <arm_neon.h>
#endif

#if defined(__GNUC__) && !defined(__clang__)
// GCC 12 reports -Wmaybe-uninitialized inside its own AVX-512 intrinsics
// (they pass _mm512_undefined_ps() as the unused merge source) at every call
// site; a known false positive that would bury real warnings in noise. The
// pragma stays in force for the rest of the including .cpp, as intended.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
