// The instruction set of the translation unit being compiled (private to
// kernels/). CMake compiles every kernels/*_isa.cpp once per ISA with that
// ISA's flags and one of SS_KERNEL_ISA_AVX512 / _AVX2 / _NEON / _SCALAR; every
// other kernel source is an ordinary (baseline) translation unit.
//
// SS_KERNEL_NS names the inline namespace that holds everything a kernel
// header defines inline (tile constants, helpers, vector math). Each ISA's
// copy of, say, conv_plan() is then a distinct symbol, so the linker can never
// merge an AVX-512-compiled copy of an inline function into the baseline code
// (the one-definition-rule trap of per-file ISA flags, which would SIGILL on
// an older CPU). tests/check_isa_isolation.sh checks the linked binaries.
//
// Kernel code tests SS_ISA_AVX512 / SS_ISA_AVX2 / SS_ISA_NEON instead of the
// compiler's __AVX512F__ etc.: with -DSHUTTERSCOPE_NATIVE=ON the scalar copy
// may be compiled for a CPU that has AVX-512, and must still be the scalar code.
#pragma once

#if defined(SS_KERNEL_ISA_AVX512)
#if !(defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512DQ__) && defined(__AVX512VL__) && \
      defined(__AVX2__) && defined(__FMA__))
#error "SS_KERNEL_ISA_AVX512 needs AVX-512 F/BW/DQ/VL, AVX2 and FMA enabled (-march=x86-64-v4)"
#endif
#define SS_KERNEL_NS isa_avx512
#define SS_ISA_TU 1
#define SS_ISA_AVX512 1
#elif defined(SS_KERNEL_ISA_AVX2)
#if !(defined(__AVX2__) && defined(__FMA__))
#error "SS_KERNEL_ISA_AVX2 needs AVX2 and FMA enabled (-march=x86-64-v3)"
#endif
#define SS_KERNEL_NS isa_avx2
#define SS_ISA_TU 1
#define SS_ISA_AVX2 1
#elif defined(SS_KERNEL_ISA_NEON)
#if !defined(__ARM_NEON)
#error "SS_KERNEL_ISA_NEON needs an AArch64 (Advanced SIMD) target"
#endif
#define SS_KERNEL_NS isa_neon
#define SS_ISA_TU 1
#define SS_ISA_NEON 1
#elif defined(SS_KERNEL_ISA_SCALAR)
#define SS_KERNEL_NS isa_scalar
#define SS_ISA_TU 1
#else
#define SS_KERNEL_NS isa_base  // baseline sources: dispatchers, references, packing
#define SS_ISA_TU 0
#endif

#ifndef SS_ISA_AVX512
#define SS_ISA_AVX512 0
#endif
#ifndef SS_ISA_AVX2
#define SS_ISA_AVX2 0
#endif
#ifndef SS_ISA_NEON
#define SS_ISA_NEON 0
#endif
