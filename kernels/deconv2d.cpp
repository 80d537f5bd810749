#include "kernels/deconv2d.h"

#include <omp.h>

#include <Eigen/Core>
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
  p.wt.resize(n);
  // wt[(o*k*k + t), i] = w[i][o][t]: row r of the GEMM result is one (o, ky, kx) tap.
  for (int i = 0; i < s.in_c; ++i)
    for (int o = 0; o < s.out_c; ++o)
      for (std::size_t t = 0; t < kk; ++t) p.wt[(o * kk + t) * s.in_c + i] = w[(std::size_t(i) * s.out_c + o) * kk + t];
  return p;
}

namespace {

// Input rows per band: enough for a ~2 MB column buffer, and at least enough
// that bands two apart never write the same output row (k - s rows overlap
// between neighbours), which is what lets each pass run its bands in parallel.
int band_rows(const Deconv2dShape& s, int H, int W) {
  const std::size_t okk = std::size_t(s.out_c) * s.k * s.k;
  const int min_rows = std::max(1, (s.k - s.stride + s.stride - 1) / s.stride);
  int nb = int(std::size_t(512) * 1024 / std::max<std::size_t>(1, okk * std::size_t(W)));
  return std::min(std::max(nb, min_rows), std::max(H, min_rows));
}

std::size_t per_thread_floats(const Deconv2dShape& s, int H, int W) {
  return std::size_t(s.out_c) * s.k * s.k * std::size_t(band_rows(s, H, W)) * W;
}

}  // namespace

std::size_t deconv2d_scratch_floats(const PackedDeconv2d& p, int H, int W, int threads) {
  if (threads <= 0) threads = omp_get_max_threads();
  const int bands = (H + band_rows(p.shape, H, W) - 1) / band_rows(p.shape, H, W);
  threads = std::max(1, std::min(threads, (bands + 1) / 2));
  return per_thread_floats(p.shape, H, W) * threads;
}

void deconv2d_f32(const PackedDeconv2d& p, const float* in, int H, int W, float* out, float* scratch,
                  std::size_t scratch_floats) {
  const Deconv2dShape& s = p.shape;
  if (reference_mode()) {
    deconv2d_f32_ref(s, in, H, W, p.weight_iokk.data(), out);
    return;
  }
  const std::size_t per = per_thread_floats(s, H, W);
  if (!scratch || scratch_floats < per) throw Error(ErrorKind::Internal, "deconv2d_f32: scratch smaller than one band buffer");
  const int Ho = s.out_h(H), Wo = s.out_w(W), k = s.k, st = s.stride, nb = band_rows(s, H, W);
  const int bands = (H + nb - 1) / nb;
  const int okk = s.out_c * k * k;
  const int nt = std::max(1, std::min<int>({omp_get_max_threads(), int(scratch_floats / per), (bands + 1) / 2}));
  using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMat> wt(p.wt.data(), okk, s.in_c);
  std::memset(out, 0, sizeof(float) * std::size_t(s.out_c) * Ho * Wo);
  for (int pass = 0; pass < 2; ++pass) {
#pragma omp parallel num_threads(nt)
    {
      float* cols = scratch + per * std::size_t(omp_get_thread_num());
#pragma omp for schedule(dynamic, 1)
      for (int b = pass; b < bands; b += 2) {
        const int r0 = b * nb, rows = std::min(nb, H - r0), n = rows * W;
        // The band as an (in_c, rows*W) matrix straight from CHW memory.
        Eigen::Map<const RowMat, 0, Eigen::OuterStride<>> xb(in + std::size_t(r0) * W, s.in_c, n,
                                                              Eigen::OuterStride<>(std::size_t(H) * W));
        Eigen::Map<RowMat> c(cols, okk, n);
        c.noalias() = wt * xb;  // (out_c*k*k, rows*W)
        // col2im: tap (o, ky, kx) of input pixel (iy, ix) lands at (s*iy+ky, s*ix+kx).
        for (int o = 0; o < s.out_c; ++o) {
          float* op = out + std::size_t(o) * Ho * Wo;
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx) {
              const float* cr = cols + std::size_t((o * k + ky) * k + kx) * n;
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
  }
}

}  // namespace ss::kernels
