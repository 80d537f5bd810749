// Optimized convolution: an implicit-im2col packed GEMM.
//   out (O, P=Ho*Wo) = W (O, K=in_c*kh*kw) x col (K, P)
// W is packed once (conv2d_pack) into kConvMR-row panels; col is packed per
// thread, one chunk of pixel columns and one kConvKC block of K at a time,
// into kConvNR-wide panels in caller scratch, so no call allocates and the
// scratch stays small whatever the image size. The micro-kernel keeps an
// MR x NR tile of outputs in registers with NR along the contiguous pixel axis,
// so stores go straight into the CHW output (or a channel slice of it).
#include <omp.h>

#include <algorithm>
#include <cstring>

#include "kernels/conv2d.h"
#include "kernels/conv2d_internal.h"
#include "kernels/gemm.h"


namespace ss::kernels {

namespace {

// im2col of K rows [k0, k0+kc) for pixel columns [p0, p0+ncols) into
// kConvNR-wide panels: dst[panel][kk][n]. Columns past P are zero so a
// partial panel's lanes stay finite.
void pack_cols(const Conv2dShape& s, const ConvPlan& pl, const float* in, int H, int W, std::size_t p0, int ncols,
               int k0, int kc, float* dst) {
  const int khw = s.kh * s.kw;
  const bool pointwise = khw == 1 && s.stride_h == 1 && s.stride_w == 1 && s.pad_h == 0 && s.pad_w == 0;
  const std::size_t HW = std::size_t(H) * W;
  const int panels = (ncols + kConvNR - 1) / kConvNR;
  for (int j = 0; j < panels; ++j) {
    const std::size_t ps = p0 + std::size_t(j) * kConvNR;
    const int valid = int(std::min<std::size_t>(kConvNR, pl.P - ps));
    float* pd = dst + std::size_t(j) * kc * kConvNR;
    if (pointwise) {
      // Output pixel p reads input pixel p: each K row is one contiguous run.
      for (int kk = 0; kk < kc; ++kk) {
        float* d = pd + kk * kConvNR;
        std::memcpy(d, in + std::size_t(k0 + kk) * HW + ps, valid * sizeof(float));
        for (int n = valid; n < kConvNR; ++n) d[n] = 0.f;
      }
      continue;
    }
    // Split the panel's columns into runs that lie in one output row.
    int seg_n0[kConvNR + 1], seg_oy[kConvNR], seg_ox[kConvNR], nseg = 0;
    for (int n = 0; n < valid;) {
      const std::size_t q = ps + n;
      const int oy = int(q / pl.wo), ox = int(q % pl.wo);
      seg_n0[nseg] = n;
      seg_oy[nseg] = oy;
      seg_ox[nseg] = ox;
      ++nseg;
      n += std::min(valid - n, pl.wo - ox);
    }
    seg_n0[nseg] = valid;
    for (int kk = 0; kk < kc; ++kk) {
      const int k = k0 + kk;
      const int ci = k / khw, rem = k % khw, ky = rem / s.kw, kx = rem % s.kw;
      const float* plane = in + std::size_t(ci) * HW;
      float* d = pd + kk * kConvNR;
      for (int g = 0; g < nseg; ++g) {
        const int n0 = seg_n0[g], n1 = seg_n0[g + 1];
        const int iy = seg_oy[g] * s.stride_h + ky - s.pad_h;
        if (iy < 0 || iy >= H) {
          for (int n = n0; n < n1; ++n) d[n] = 0.f;
          continue;
        }
        const float* row = plane + std::size_t(iy) * W;
        const int ix0 = seg_ox[g] * s.stride_w + kx - s.pad_w;
        if (s.stride_w == 1) {
          // Columns whose input x lies in [0, W): one memcpy, zeros around it.
          const int a = std::clamp(n0 - ix0 + 0, n0, n1);       // first n with ix >= 0
          const int b = std::clamp(n0 + (W - ix0), n0, n1);     // first n with ix >= W
          for (int n = n0; n < a; ++n) d[n] = 0.f;
          if (b > a) std::memcpy(d + a, row + (ix0 + (a - n0)), (b - a) * sizeof(float));
          for (int n = std::max(a, b); n < n1; ++n) d[n] = 0.f;
        } else {
          for (int n = n0; n < n1; ++n) {
            const int ix = ix0 + (n - n0) * s.stride_w;
            d[n] = (ix >= 0 && ix < W) ? row[ix] : 0.f;
          }
        }
      }
      for (int n = valid; n < kConvNR; ++n) d[n] = 0.f;
    }
  }
}

}  // namespace

void conv2d_f32_packed(const PackedConv2d& p, const ConvPlan& pl, const float* in, int H, int W, Activation act,
                       float* out, float* scratch) {
  const Conv2dShape& s = p.shape;
  const int nob = (s.out_c + kConvMR - 1) / kConvMR;
  const float* A = p.packed.get();
  // Bias padded to whole MR blocks so the kernel reads kConvMR values.
  const int nt = std::max(1, std::min({omp_get_max_threads(), kConvMaxThreads, pl.chunks}));
#pragma omp parallel num_threads(nt)
  {
    float* bs = scratch + std::size_t(omp_get_thread_num()) * pl.per_thread;
    float bias_blk[kConvMR];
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

}  // namespace ss::kernels
