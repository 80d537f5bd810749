// Optimized convolution: an implicit-im2col packed GEMM.
//   out (O, P=Ho*Wo) = W (O, K=in_c*kh*kw) x col (K, P)
// W is packed once (conv2d_pack) into kConvMR-row panels; col is packed per
// thread, one chunk of pixel columns and one kConvKC block of K at a time,
// into kConvNR-wide panels in caller scratch, so no call allocates and the
// scratch stays small whatever the image size. The micro-kernel keeps an
// MR x NR tile of outputs in registers with NR along the contiguous pixel axis,
// so stores go straight into the CHW output (or a channel slice of it).
// Compiled once per ISA (isa_config.h); the tile sizes come from that ISA's gemm.h.
#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <cstring>

#include "kernels/conv2d.h"
#include "kernels/conv2d_internal.h"
#include "kernels/gemm.h"
#include "kernels/isa_kernels.h"
#include "kernels/simd_platform.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

namespace {

// d[n] = row[ix0 + n*sw] for n < cnt where that index lies in [0, W), else 0.
// One im2col run of a panel row; cnt <= kConvNR. The AVX-512 version reads
// with masked loads (stride 1), masked loads + permute (stride 2) or masked
// gathers (other strides, border runs) and masked stores, so it never touches
// memory outside the row or the panel row.
inline void fill_run(const float* row, long W, long ix0, int sw, float* d, int cnt) {
#if SS_ISA_AVX512
  const __m512i step = _mm512_mullo_epi32(_mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
                                          _mm512_set1_epi32(sw));
  const __m512i zero = _mm512_setzero_si512(), wv = _mm512_set1_epi32(int(W));
  for (int base = 0; base < cnt; base += 16) {
    const int m = std::min(16, cnt - base);
    const __mmask16 lanes = m == 16 ? __mmask16(0xFFFF) : __mmask16((1u << m) - 1);
    const long first = ix0 + long(base) * sw;
    __mmask16 ok = lanes;
    __m512 v;
    if (first >= 0 && first + long(m - 1) * sw < W) {
      if (sw == 1) {
        v = _mm512_maskz_loadu_ps(ok, row + first);
      } else if (sw == 2) {
        // Gathers are slow on this core; two masked loads and a lane permute
        // (even lanes of the 32 floats from `first`) do the same job.
        const long avail = std::min<long>(32, W - first);
        const __mmask16 mlo = avail >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << avail) - 1);
        const __mmask16 mhi = avail >= 32 ? __mmask16(0xFFFF) : avail > 16 ? __mmask16((1u << (avail - 16)) - 1) : 0;
        const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        v = _mm512_permutex2var_ps(_mm512_maskz_loadu_ps(mlo, row + first), even,
                                   _mm512_maskz_loadu_ps(mhi, row + first + 16));
      } else {
        v = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), ok, step, row + first, 4);
      }
    } else {
      // Partly outside: lanes whose index is in range; far-outside runs
      // (|first| beyond int) have no lane inside at all.
      if (first >= W || first + long(m - 1) * sw < 0) {
        ok = 0;
        v = _mm512_setzero_ps();
      } else {
        const __m512i ix = _mm512_add_epi32(_mm512_set1_epi32(int(first)), step);
        ok &= _mm512_cmpge_epi32_mask(ix, zero) & _mm512_cmplt_epi32_mask(ix, wv);
        v = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), ok, ix, row, 4);
      }
    }
    _mm512_mask_storeu_ps(d + base, lanes, v);
  }
#else
  for (int n = 0; n < cnt; ++n) {
    const long ix = ix0 + long(n) * sw;
    d[n] = (ix >= 0 && ix < W) ? row[ix] : 0.f;
  }
#endif
}

// Output columns of one panel split into runs that each lie in one output row.
struct PanelRuns {
  int valid = 0, nseg = 0;
  int n0[kConvNR + 1], oy[kConvNR], ox[kConvNR];
};

// Row kk (input channel ci, tap ky/kx) of one panel.
inline void pack_panel_row(const Conv2dShape& s, const float* in, int H, int W, const PanelRuns& pr, int ci, int ky,
                           int kx, float* d) {
  if (pr.nseg == 1 && pr.valid == kConvNR) {
    // Common case on wide images: the whole panel is one output-row run.
    const int iy = pr.oy[0] * s.stride_h + ky - s.pad_h;
    const int ix0 = pr.ox[0] * s.stride_w + kx - s.pad_w;
    if (s.stride_w == 1 && iy >= 0 && iy < H && ix0 >= 0 && ix0 + kConvNR <= W) {
      std::memcpy(d, in + (std::size_t(ci) * H + iy) * W + ix0, kConvNR * sizeof(float));
      return;
    }
#if SS_ISA_AVX512
    if (s.stride_w == 2 && iy >= 0 && iy < H && ix0 >= 0 && ix0 + 2 * kConvNR <= W) {
      // Interior stride-2 row: even lanes of 64 consecutive inputs.
      const float* src = in + (std::size_t(ci) * H + iy) * W + ix0;
      const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
      _mm512_storeu_ps(d, _mm512_permutex2var_ps(_mm512_loadu_ps(src), even, _mm512_loadu_ps(src + 16)));
      _mm512_storeu_ps(d + 16, _mm512_permutex2var_ps(_mm512_loadu_ps(src + 32), even, _mm512_loadu_ps(src + 48)));
      return;
    }
    if (s.stride_w == 1 && ix0 > -kConvNR && ix0 < W) {
      // Left/right border rows: lanes [lo, hi) read the image, the rest are padding.
      if (iy < 0 || iy >= H) {
        _mm512_storeu_ps(d, _mm512_setzero_ps());
        _mm512_storeu_ps(d + 16, _mm512_setzero_ps());
        return;
      }
      const int lo = std::max(0, -ix0), hi = std::min(kConvNR, W - ix0);
      const uint64_t m = ((1ull << hi) - 1) & ~((1ull << lo) - 1);
      const float* src = in + (std::size_t(ci) * H + iy) * W + ix0;  // lanes < lo never read
      _mm512_storeu_ps(d, _mm512_maskz_loadu_ps(__mmask16(m & 0xFFFF), src));
      _mm512_storeu_ps(d + 16, _mm512_maskz_loadu_ps(__mmask16(m >> 16), src + 16));
      return;
    }
#endif
  }
  const float* plane = in + std::size_t(ci) * H * W;
  for (int g = 0; g < pr.nseg; ++g) {
    const int n0 = pr.n0[g], n1 = pr.n0[g + 1];
    const int iy = pr.oy[g] * s.stride_h + ky - s.pad_h;
    if (iy < 0 || iy >= H) {
      for (int n = n0; n < n1; ++n) d[n] = 0.f;
      continue;
    }
    const int ix0 = pr.ox[g] * s.stride_w + kx - s.pad_w;
    fill_run(plane + std::size_t(iy) * W, W, ix0, s.stride_w, d + n0, n1 - n0);
  }
  for (int n = pr.valid; n < kConvNR; ++n) d[n] = 0.f;
}

// im2col of K rows [k0, k0+kc) for pixel columns [p0, p0+ncols) into
// kConvNR-wide panels: dst[panel][kk][n]. Columns past P are zero so a
// partial panel's lanes stay finite. K rows are the outer loop so the input
// is read as a few long sequential runs (one per channel and tap row) that
// the hardware prefetcher follows, not as panels x rows short streams.
void pack_cols(const Conv2dShape& s, const ConvPlan& pl, const float* in, int H, int W, std::size_t p0, int ncols,
               int k0, int kc, float* dst) {
  const int khw = s.kh * s.kw;
  const bool pointwise = khw == 1 && s.stride_h == 1 && s.stride_w == 1 && s.pad_h == 0 && s.pad_w == 0;
  const std::size_t HW = std::size_t(H) * W;
  const int panels = (ncols + kConvNR - 1) / kConvNR;
  const std::size_t pstride = std::size_t(kc) * kConvNR;  // floats per packed panel
  if (pointwise) {
    // Output pixel p reads input pixel p: each K row is one contiguous run.
    for (int kk = 0; kk < kc; ++kk) {
      const float* src = in + std::size_t(k0 + kk) * HW;
      for (int j = 0; j < panels; ++j) {
        const std::size_t ps = p0 + std::size_t(j) * kConvNR;
        const int valid = int(std::min<std::size_t>(kConvNR, pl.P - ps));
        float* d = dst + j * pstride + kk * kConvNR;
        if (valid == kConvNR) {
          std::memcpy(d, src + ps, kConvNR * sizeof(float));
          continue;
        }
        fill_run(src, long(HW), long(ps), 1, d, valid);
        for (int n = valid; n < kConvNR; ++n) d[n] = 0.f;
      }
    }
    return;
  }
  PanelRuns runs[kConvNC / kConvNR];
  for (int j = 0; j < panels; ++j) {
    PanelRuns& pr = runs[j];
    const std::size_t ps = p0 + std::size_t(j) * kConvNR;
    pr.valid = int(std::min<std::size_t>(kConvNR, pl.P - ps));
    pr.nseg = 0;
    for (int n = 0; n < pr.valid;) {
      const std::size_t q = ps + n;
      const int oy = int(q / pl.wo), ox = int(q % pl.wo);
      pr.n0[pr.nseg] = n, pr.oy[pr.nseg] = oy, pr.ox[pr.nseg] = ox;
      ++pr.nseg;
      n += std::min(pr.valid - n, pl.wo - ox);
    }
    pr.n0[pr.nseg] = pr.valid;
  }
  // Decode K rows into (channel, ky, kx) incrementally: an integer division
  // per row and panel cost more than the copy itself.
  int ci = k0 / khw, ky = (k0 % khw) / s.kw, kx = (k0 % khw) % s.kw;
  // The input rows this chunk reads, per channel: the next channel's are
  // prefetched when a channel starts, so its first taps do not wait on L3.
  const PanelRuns& last = runs[panels - 1];
  const int iy_lo = std::max(0, runs[0].oy[0] * s.stride_h - s.pad_h);
  const int iy_hi = std::min(H - 1, last.oy[last.nseg - 1] * s.stride_h + s.kh - 1 - s.pad_h);
  const int ci_end = (k0 + kc + khw - 1) / khw;  // channels of this K block
  for (int kk = 0; kk < kc; ++kk) {
    if (ky == 0 && kx == 0 && ci + 1 < ci_end && iy_lo <= iy_hi) {
      const char* p0 = reinterpret_cast<const char*>(in + (std::size_t(ci + 1) * H + iy_lo) * W);
      const std::size_t bytes = std::size_t(iy_hi - iy_lo + 1) * W * sizeof(float);
      for (std::size_t b = 0; b < bytes; b += 64) __builtin_prefetch(p0 + b, 0, 3);
    }
    for (int j = 0; j < panels; ++j) pack_panel_row(s, in, H, W, runs[j], ci, ky, kx, dst + j * pstride + kk * kConvNR);
    if (++kx == s.kw) {
      kx = 0;
      if (++ky == s.kh) ky = 0, ++ci;
    }
  }
}

}  // namespace

void conv2d_f32_packed(const PackedConv2d& p, const ConvPlan& pl, const float* in, int H, int W, Activation act,
                       float* out, float* scratch) {
  const Conv2dShape& s = p.shape;
  const int nob = (s.out_c + kConvMR - 1) / kConvMR;
  const float* A = p.packed.get();
  const int nt = std::max(1, std::min({omp_get_max_threads(), kConvMaxThreads, pl.chunks}));
#pragma omp parallel num_threads(nt)
  {
    float* bs = scratch + std::size_t(omp_get_thread_num()) * pl.thread_stride;
    float bias_blk[kConvMR];  // bias padded to a whole MR block: the kernel reads kConvMR values
#pragma omp for schedule(static)
    for (int ch = 0; ch < pl.chunks; ++ch) {
      const std::size_t p0 = std::size_t(ch) * pl.nc;
      const int ncols = int(std::min<std::size_t>(pl.nc, pl.P - p0));
      const int panels = (ncols + kConvNR - 1) / kConvNR;
      for (std::size_t k0 = 0; k0 < pl.K; k0 += pl.kc) {
        const int kc = int(std::min<std::size_t>(pl.kc, pl.K - k0));
        pack_cols(s, pl, in, H, W, p0, ncols, int(k0), kc, bs);
        for (int ob = 0; ob < nob; ++ob) {
          const int o0 = ob * kConvMR;
          GemmTile t;
          t.ldc = pl.P;
          t.ldb = kConvNR;
          t.mr = std::min(kConvMR, s.out_c - o0);
          for (int r = 0; r < kConvMR; ++r) bias_blk[r] = r < t.mr ? p.bias[o0 + r] : 0.f;
          t.bias = bias_blk;
          t.first = k0 == 0;
          t.last = k0 + kc >= pl.K;
          t.act = act;
          const float* Ab = A + (std::size_t(ob) * pl.K + k0) * kConvMR;
          for (int j = 0; j < panels; ++j) {
            t.nr = std::min(kConvNR, ncols - j * kConvNR);
            float* C = out + std::size_t(o0) * pl.P + p0 + std::size_t(j) * kConvNR;
            f32_gemm_tile(kc, Ab, bs + std::size_t(j) * kc * kConvNR, C, t);
          }
        }
      }
    }
  }
}

std::size_t conv2d_scratch_floats_opt(const Conv2dShape& s, int H, int W) { return conv_plan(s, H, W).scratch_floats; }

void conv2d_f32_opt(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out, float* scratch) {
  conv2d_f32_packed(p, conv_plan(p.shape, H, W), in, H, W, act, out, scratch);
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
