// Helpers shared by the reference and optimized convolution (private to
// kernels/). Everything is in the per-ISA inline namespace (isa_config.h); the
// tile-dependent part exists only in the per-ISA sources.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <memory>
#include <new>

#include "kernels/conv2d.h"
#include "kernels/isa_config.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

inline float apply_activation(Activation a, float v) {
  switch (a) {
    case Activation::ReLU: return v > 0.f ? v : 0.f;
    case Activation::Sigmoid: return 1.f / (1.f + std::exp(-v));
    case Activation::Tanh: return std::tanh(v);
    case Activation::None: break;
  }
  return v;
}

inline std::shared_ptr<float> conv_alloc_aligned(std::size_t n) {
  void* p = std::aligned_alloc(64, ((n * sizeof(float) + 63) / 64 + 1) * 64);
  if (!p) throw std::bad_alloc();
  return std::shared_ptr<float>(static_cast<float*>(p), [](float* q) { std::free(q); });
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels

#if SS_ISA_TU
#include "kernels/gemm.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

// Register tile of the GEMM micro-kernel (gemm.h): kConvMR output channels
// (broadcast weights) x kConvNR output pixels (vector lanes, contiguous in CHW).
constexpr int kConvMR = kGemmMR, kConvNR = kGemmNR;
// Reduction block: one B panel (kConvKC x kConvNR) stays in L1 across all
// output-channel blocks.
constexpr int kConvKC = 256;
// Most pixel columns one thread packs at once: kConvKC x kConvNC floats of
// scratch per thread (256 KiB with AVX-512), well inside L2.
constexpr int kConvNC = 8 * kConvNR;
// Scratch is planned for at most this many threads so its size does not
// depend on the OpenMP setting at planning time; more threads are not used.
constexpr int kConvMaxThreads = 8;
// Gap between two threads' scratch regions. Measured on the 2-core Zen 5 VM
// (BENCHMARKS.md, Peers, "Session 3"; commit 3ed2ba1): with the regions back to back, or
// up to ~256 KiB apart, each of two threads ran 25-35% slower than alone, and
// 2 threads gained only 1.2-1.4x; from 384 KiB on they gained 1.7-1.9x, as
// much as two separate allocations. The cause is not identified (no hardware
// counters in the VM); 512 KiB keeps a margin. It costs address space, and
// RSS only where the arena touches it.
constexpr std::size_t kConvThreadGapFloats = (512u << 10) / sizeof(float);

struct ConvPlan {
  int ho = 0, wo = 0;
  std::size_t K = 0, P = 0;  // reduction length in_c*kh*kw; output pixels ho*wo
  int kc = 0;                // reduction block actually used
  int nc = 0;                // pixel columns per chunk (multiple of kConvNR)
  int chunks = 0;
  std::size_t per_thread = 0;    // floats of packed columns one thread uses
  std::size_t thread_stride = 0; // floats from one thread's region to the next: per_thread + the gap
  std::size_t scratch_floats = 0;
};

inline ConvPlan conv_plan(const Conv2dShape& s, int H, int W) {
  ConvPlan c;
  c.ho = s.out_h(H);
  c.wo = s.out_w(W);
  if (c.ho <= 0 || c.wo <= 0 || H <= 0 || W <= 0) {
    c.ho = c.wo = 0;
    return c;
  }
  c.K = std::size_t(s.in_c) * s.kh * s.kw;
  c.P = std::size_t(c.ho) * c.wo;
  // Equal K blocks (576 -> 3 x 192, not 256+256+64): a short last block would
  // pay the tile's load/store of C for little work.
  const std::size_t kblocks = (c.K + kConvKC - 1) / kConvKC;
  c.kc = int((c.K + kblocks - 1) / kblocks);
  const std::size_t panels = (c.P + kConvNR - 1) / kConvNR;
  // Enough chunks that kConvMaxThreads threads all get work on small images.
  std::size_t per_chunk = (panels + kConvMaxThreads - 1) / kConvMaxThreads;
  constexpr std::size_t kMaxPer = kConvNC / kConvNR;
  if (per_chunk > kMaxPer) {
    // Large images: the chunk size that splits best over 2 threads (the
    // product's 2-core target), among kMaxPer..kMaxPer/2+1 panels, largest on
    // ties. The static schedule gives thread 0 the first ceil(chunks/2): at
    // 640x480 RAFT's 1/8 grid has 150 panels, 19 chunks of 8 = 80:70 panels,
    // 30 chunks of 5 = 75:75.
    std::size_t best = kMaxPer, best_span = panels;
    for (std::size_t pc = kMaxPer; pc > kMaxPer / 2; --pc) {
      const std::size_t chunks = (panels + pc - 1) / pc;
      const std::size_t span = std::min(panels, (chunks + 1) / 2 * pc);
      if (span < best_span) best = pc, best_span = span;
    }
    per_chunk = best;
  }
  if (per_chunk < 1) per_chunk = 1;
  c.nc = int(per_chunk) * kConvNR;
  c.chunks = int((panels + per_chunk - 1) / per_chunk);
  c.per_thread = std::size_t(c.kc) * c.nc;
  const int t = c.chunks < kConvMaxThreads ? c.chunks : kConvMaxThreads;
  c.thread_stride = (c.per_thread + 15) / 16 * 16 + kConvThreadGapFloats;
  c.scratch_floats = c.thread_stride * std::size_t(t - 1) + c.per_thread;
  return c;
}

// The packed GEMM path (conv2d_isa.cpp); arguments already validated (conv2d.cpp).
void conv2d_f32_packed(const PackedConv2d& p, const ConvPlan& plan, const float* in, int H, int W, Activation act,
                       float* out, float* scratch);

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
#endif  // SS_ISA_TU
