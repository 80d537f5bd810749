#include "kernels/deconv2d.h"

#include <omp.h>

#include <algorithm>
#include <cstring>
#include "nn/error.h"

#include "kernels/kernel_path.h"

namespace ss::kernels {

void deconv2d_f32_ref(const Deconv2dShape& s, const float* in, int H, int W, const float* w, float* out) {
  const int Ho = s.out_h(H), Wo = s.out_w(W), k = s.k, st = s.stride;
  std::fill(out, out + std::size_t(s.out_c) * Ho * Wo, 0.f);
  for (int i = 0; i < s.in_c; ++i)
    for (int iy = 0; iy < H; ++iy)
      for (int ix = 0; ix < W; ++ix) {
        const float v = in[(std::size_t(i) * H + iy) * W + ix];
        for (int o = 0; o < s.out_c; ++o) {
          const float* wk = w + (std::size_t(i) * s.out_c + o) * k * k;
          float* op = out + std::size_t(o) * Ho * Wo;
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx)
              op[std::size_t(st * iy + ky) * Wo + st * ix + kx] += v * wk[ky * k + kx];
        }
      }
}

PackedDeconv2d deconv2d_pack(const Deconv2dShape& s, const float* w) {
  if (s.in_c <= 0 || s.out_c <= 0 || s.k <= 0 || s.stride <= 0) throw Error(ErrorKind::Internal, "deconv2d_pack: bad shape");
  PackedDeconv2d p;
  p.shape = s;
  const std::size_t kk = std::size_t(s.k) * s.k, n = std::size_t(s.in_c) * s.out_c * kk;
  p.weight_iokk.assign(w, w + n);
  // wt[(o*k*k + t), i] = w[i][o][t]: output channel r of the 1x1 conv is one (o, ky, kx) tap.
  std::vector<float> wt(n);  // (out_c*k*k, in_c, 1, 1)
  for (int i = 0; i < s.in_c; ++i)
    for (int o = 0; o < s.out_c; ++o)
      for (std::size_t t = 0; t < kk; ++t) wt[(o * kk + t) * s.in_c + i] = w[(std::size_t(i) * s.out_c + o) * kk + t];
  Conv2dShape g;
  g.in_c = s.in_c;
  g.out_c = int(std::size_t(s.out_c) * kk);
  p.taps = conv2d_pack(g, wt.data(), nullptr);
  return p;
}

namespace {

// Input rows per band: the taps of a band take at most ~8 MB (a band is one
// GEMM; bigger ones amortise its packing), and at least one row.
int band_rows(const Deconv2dShape& s, int H, int W) {
  const std::size_t okk = std::size_t(s.out_c) * s.k * s.k;
  const int nb = int(std::size_t(2) * 1024 * 1024 / std::max<std::size_t>(1, okk * std::size_t(W)));
  return std::clamp(nb, 1, std::max(H, 1));
}

struct DeconvScratch {
  int rows = 0;  // input rows per band
  std::size_t band_in = 0, taps = 0, gemm = 0;
  std::size_t total() const { return band_in + taps + gemm; }
};

DeconvScratch scratch_plan(const PackedDeconv2d& p, int H, int W) {
  const Deconv2dShape& s = p.shape;
  const int nb = band_rows(s, H, W);
  DeconvScratch d;
  d.rows = nb;
  // A single band reads the input in place; several need a contiguous copy
  // (channel planes of a band are H*W apart in the input).
  d.band_in = nb < H ? std::size_t(s.in_c) * nb * W : 0;
  d.taps = std::size_t(s.out_c) * s.k * s.k * nb * W;
  d.gemm = conv2d_scratch_floats(p.taps, nb, W);
  return d;
}

// col2im for kernel = 2 x stride (Caffe's bilinear-style upsampling deconvs,
// 4/2 and 8/4), output-centric: output (ST*by + py, ST*bx + px) sums exactly
// the taps (py [+ST], px [+ST]) of input pixels (by [-1], bx [-1]). Each
// output row is written in one pass over a contiguous run: stored by the
// first input row that reaches it (iy - 1's lower taps), completed by the
// second (iy's upper taps), so the output needs no clearing and no strided
// read-modify-write. Bands arrive in input-row order, so a row's two input
// rows are always seen in that order.
template <int ST>
void col2im_k2s(const float* taps /* (out_c*K*K, rows, W) */, int out_c, int r0, int rows, int H, int W, int Wo,
                float* out) {
  constexpr int K = 2 * ST;
  const std::size_t n = std::size_t(rows) * W;
  const int Ho = (H - 1) * ST + K;
#pragma omp parallel for schedule(static)
  for (int o = 0; o < out_c; ++o) {
    float* op = out + std::size_t(o) * Ho * Wo;
    const float* t = taps + std::size_t(o) * K * K * n;
    for (int iy = 0; iy < rows; ++iy) {
      const int gy = r0 + iy;
      for (int half = 0; half < 2; ++half)  // 0: taps ky < ST onto row ST*gy+py; 1: ky >= ST onto ST*(gy+1)+py
        for (int py = 0; py < ST; ++py) {
          const int ky = py + half * ST;
          float* orow = op + std::size_t(ST * (gy + half) + py) * Wo;
          // Rows ST*gy+py for gy > 0 were stored by input row gy-1's lower
          // taps; everything else is reached here first.
          const bool accumulate = half == 0 && gy > 0;
          const float* a[ST];  // tap (ky, px) of input column j lands at ST*j + px
          const float* b[ST];  // tap (ky, px+ST) of input column j-1
          for (int px = 0; px < ST; ++px) {
            a[px] = t + std::size_t(ky * K + px) * n + std::size_t(iy) * W;
            b[px] = t + std::size_t(ky * K + px + ST) * n + std::size_t(iy) * W;
          }
          // j = 0: only a; j = W: only b.
          for (int px = 0; px < ST; ++px) orow[px] = (accumulate ? orow[px] : 0.f) + a[px][0];
          if (accumulate) {
            for (int j = 1; j < W; ++j)
              for (int px = 0; px < ST; ++px) orow[ST * j + px] += a[px][j] + b[px][j - 1];
          } else {
            for (int j = 1; j < W; ++j)
              for (int px = 0; px < ST; ++px) orow[ST * j + px] = a[px][j] + b[px][j - 1];
          }
          for (int px = 0; px < ST; ++px) orow[ST * W + px] = (accumulate ? orow[ST * W + px] : 0.f) + b[px][W - 1];
        }
    }
  }
}

}  // namespace

std::size_t deconv2d_scratch_floats(const PackedDeconv2d& p, int H, int W) {
  return scratch_plan(p, H, W).total();
}

void deconv2d_f32(const PackedDeconv2d& p, const float* in, int H, int W, float* out, float* scratch,
                  std::size_t scratch_floats) {
  const Deconv2dShape& s = p.shape;
  if (reference_mode()) {
    deconv2d_f32_ref(s, in, H, W, p.weight_iokk.data(), out);
    return;
  }
  const DeconvScratch plan = scratch_plan(p, H, W);
  if (!scratch || scratch_floats < plan.total())
    throw Error(ErrorKind::Internal, "deconv2d_f32: scratch smaller than deconv2d_scratch_floats()");
  const int Ho = s.out_h(H), Wo = s.out_w(W), k = s.k, st = s.stride, nb = plan.rows;
  float* band_in = scratch;                 // (in_c, rows, W) when there are several bands
  float* taps = scratch + plan.band_in;     // (out_c*k*k, rows, W)
  float* gemm_scratch = taps + plan.taps;
  // Kernel = 2 x stride (the blur net's 4/2 and 8/4): col2im_k2s writes every
  // output element itself; other shapes accumulate into a cleared output.
  const bool k2s = k == 2 * st && (st == 2 || st == 4);
  if (!k2s) std::memset(out, 0, sizeof(float) * std::size_t(s.out_c) * Ho * Wo);
  for (int r0 = 0; r0 < H; r0 += nb) {
    const int rows = std::min(nb, H - r0);
    const std::size_t n = std::size_t(rows) * W;
    const float* xb = in;  // (in_c, rows, W)
    if (plan.band_in) {
#pragma omp parallel for schedule(static)
      for (int i = 0; i < s.in_c; ++i)
        std::memcpy(band_in + i * n, in + (std::size_t(i) * H + r0) * W, n * sizeof(float));
      xb = band_in;
    }
    conv2d_f32(p.taps, xb, rows, W, Activation::None, taps, gemm_scratch);  // (out_c*k*k, rows, W)
    if (k2s) {
      if (st == 2)
        col2im_k2s<2>(taps, s.out_c, r0, rows, H, W, Wo, out);
      else
        col2im_k2s<4>(taps, s.out_c, r0, rows, H, W, Wo, out);
      continue;
    }
    // col2im: tap (o, ky, kx) of input pixel (iy, ix) lands at (s*iy+ky, s*ix+kx).
    // One output channel per thread: taps of one channel overlap (k > s), of
    // different channels never.
#pragma omp parallel for schedule(static)
    for (int o = 0; o < s.out_c; ++o) {
      float* op = out + std::size_t(o) * Ho * Wo;
      for (int ky = 0; ky < k; ++ky)
        for (int kx = 0; kx < k; ++kx) {
          const float* cr = taps + std::size_t((o * k + ky) * k + kx) * n;
          for (int iy = 0; iy < rows; ++iy) {
            float* orow = op + std::size_t(st * (r0 + iy) + ky) * Wo + kx;
            const float* crow = cr + std::size_t(iy) * W;
            if (st == 1) {
              for (int ix = 0; ix < W; ++ix) orow[ix] += crow[ix];
            } else {
              for (int ix = 0; ix < W; ++ix) orow[st * ix] += crow[ix];
            }
          }
        }
    }
  }
}

}  // namespace ss::kernels
