#include "kernels/deconv2d.h"

#include <omp.h>

#include <algorithm>
#include <cstring>
#include "core/error.h"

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
  if (s.in_c <= 0 || s.out_c <= 0 || s.k <= 0 || s.stride <= 0)
    throw Error(ErrorKind::Internal, "deconv2d_pack: invalid deconvolution shape");
  if (!w) throw Error(ErrorKind::Internal, "deconv2d_pack: no weights");
  PackedDeconv2d p;
  p.shape = s;
  const int k = s.k, st = s.stride;
  const std::size_t kk = std::size_t(k) * k, n = std::size_t(s.in_c) * s.out_c * kk;
  p.weight_iokk.assign(w, w + n);
  auto wio = [&](int i, int o, int ky, int kx) { return w[(std::size_t(i) * s.out_c + o) * kk + ky * k + kx]; };
  Conv2dShape g;
  g.in_c = s.in_c;
  p.phase_form = k == 2 * st;
  if (p.phase_form) {
    // Phase (py, px) of output block (by, bx) = sum over a, b in {0,1} of
    // in[by - 1 + a][bx - 1 + b] * w[.][.][py + st*(1-a)][px + st*(1-b)]:
    // a 2x2 convolution over the input padded by one pixel.
    const int ss = st * st;
    g.out_c = s.out_c * ss;
    g.kh = g.kw = 2;
    g.pad_w = 1;  // rows are padded by the band copy, which needs a copy anyway
    std::vector<float> wt(std::size_t(g.out_c) * s.in_c * 4);  // (out_c*s*s, in_c, 2, 2)
    for (int o = 0; o < s.out_c; ++o)
      for (int py = 0; py < st; ++py)
        for (int px = 0; px < st; ++px)
          for (int i = 0; i < s.in_c; ++i)
            for (int a = 0; a < 2; ++a)
              for (int b = 0; b < 2; ++b)
                wt[((std::size_t(o * ss + py * st + px) * s.in_c + i) * 2 + a) * 2 + b] =
                    wio(i, o, py + st * (1 - a), px + st * (1 - b));
    p.gemm = conv2d_pack(g, wt.data(), nullptr);
    return p;
  }
  // wt[(o*k*k + t), i] = w[i][o][t]: output channel r of the 1x1 conv is one (o, ky, kx) tap.
  g.out_c = int(std::size_t(s.out_c) * kk);
  std::vector<float> wt(n);  // (out_c*k*k, in_c, 1, 1)
  for (int i = 0; i < s.in_c; ++i)
    for (int o = 0; o < s.out_c; ++o)
      for (int ky = 0; ky < k; ++ky)
        for (int kx = 0; kx < k; ++kx) wt[(o * kk + ky * k + kx) * s.in_c + i] = wio(i, o, ky, kx);
  p.gemm = conv2d_pack(g, wt.data(), nullptr);
  return p;
}

namespace {

// GEMM output rows per band (output block rows in the phase form, input rows
// in the taps form): the band's GEMM output takes at most ~8 MB (a band is
// one GEMM; bigger ones amortise its packing), and at least one row.
int band_rows(std::size_t gemm_out_c, int row_len, int rows_total) {
  const int nb = int(std::size_t(2) * 1024 * 1024 / std::max<std::size_t>(1, gemm_out_c * std::size_t(row_len)));
  return std::clamp(nb, 1, std::max(rows_total, 1));
}

struct DeconvScratch {
  int rows = 0;  // GEMM output rows per band
  std::size_t band_in = 0, gemm_out = 0, gemm = 0;
  std::size_t total() const { return band_in + gemm_out + gemm; }
};

// The GEMM's scratch for bands of `rows` GEMM input rows and, when `total`
// is not a multiple of it, the shorter last band: the conv's scratch is not
// monotonic in the input size (its chunking balances the pixel columns over
// the threads), so the last band may need more than a full one.
std::size_t band_gemm_scratch(const PackedConv2d& gemm, int rows, int total, int extra_rows, int W) {
  std::size_t need = conv2d_scratch_floats(gemm, rows + extra_rows, W);
  if (const int last = total % rows) need = std::max(need, conv2d_scratch_floats(gemm, last + extra_rows, W));
  return need;
}

DeconvScratch scratch_plan(const PackedDeconv2d& p, int H, int W) {
  const Deconv2dShape& s = p.shape;
  const std::size_t gemm_out_c = std::size_t(p.gemm.shape.out_c);
  DeconvScratch d;
  if (p.phase_form) {
    // H + 1 block rows; block row by reads input rows by - 1 and by, so a
    // band of `rows` block rows copies rows + 1 input rows (zero outside).
    d.rows = band_rows(gemm_out_c, W + 1, H + 1);
    d.band_in = std::size_t(s.in_c) * (d.rows + 1) * W;
    d.gemm_out = gemm_out_c * d.rows * (W + 1);
    d.gemm = band_gemm_scratch(p.gemm, d.rows, H + 1, 1, W);
    return d;
  }
  d.rows = band_rows(gemm_out_c, W, H);
  // A single band reads the input in place; several need a contiguous copy
  // (channel planes of a band are H*W apart in the input).
  d.band_in = d.rows < H ? std::size_t(s.in_c) * d.rows * W : 0;
  d.gemm_out = gemm_out_c * d.rows * W;
  d.gemm = band_gemm_scratch(p.gemm, d.rows, H, 0, W);
  return d;
}

// Phase form, one band of block rows [b0, b0 + rows): 2x2 conv over input
// rows b0 - 1 .. b0 + rows - 1, then each output row s*by + py is written
// in one pass, interleaving the s phases px (every output element is
// written exactly once, so the output needs no clearing).
void deconv_phase_band(const PackedDeconv2d& p, const float* in, int H, int W, int b0, int rows, float* out,
                       float* band_in, float* phases, float* gemm_scratch, std::size_t gemm_scratch_floats) {
  const Deconv2dShape& s = p.shape;
  const int st = s.stride, ss = st * st, Wb = W + 1, Wo = s.out_w(W), Ho = s.out_h(H);
  const std::size_t plane = std::size_t(rows + 1) * W;
#pragma omp parallel for schedule(static)
  for (int i = 0; i < s.in_c; ++i)
    for (int j = 0; j <= rows; ++j) {
      const int iy = b0 - 1 + j;
      float* dst = band_in + i * plane + std::size_t(j) * W;
      if (iy < 0 || iy >= H)
        std::memset(dst, 0, sizeof(float) * W);
      else
        std::memcpy(dst, in + (std::size_t(i) * H + iy) * W, sizeof(float) * W);
    }
  conv2d_f32(p.gemm, band_in, rows + 1, W, Activation::None, phases, gemm_scratch, gemm_scratch_floats);  // (out_c*s*s, rows, W+1)
  const std::size_t pplane = std::size_t(rows) * Wb;
#pragma omp parallel for schedule(static)
  for (int o = 0; o < s.out_c; ++o)
    for (int r = 0; r < rows; ++r)
      for (int py = 0; py < st; ++py) {
        float* orow = out + (std::size_t(o) * Ho + std::size_t(st) * (b0 + r) + py) * Wo;
        const float* ph = phases + std::size_t(o * ss + py * st) * pplane + std::size_t(r) * Wb;
        if (st == 2) {
          const float *p0 = ph, *p1 = ph + pplane;
          for (int bx = 0; bx < Wb; ++bx) orow[2 * bx] = p0[bx], orow[2 * bx + 1] = p1[bx];
        } else if (st == 4) {
          const float *p0 = ph, *p1 = ph + pplane, *p2 = ph + 2 * pplane, *p3 = ph + 3 * pplane;
          for (int bx = 0; bx < Wb; ++bx)
            orow[4 * bx] = p0[bx], orow[4 * bx + 1] = p1[bx], orow[4 * bx + 2] = p2[bx], orow[4 * bx + 3] = p3[bx];
        } else {
          for (int bx = 0; bx < Wb; ++bx)
            for (int px = 0; px < st; ++px) orow[st * bx + px] = ph[px * pplane + bx];
        }
      }
}

}  // namespace

std::size_t deconv2d_scratch_floats(const PackedDeconv2d& p, int H, int W) {
  if (H <= 0 || W <= 0) return 0;
  return scratch_plan(p, H, W).total();
}

void deconv2d_f32(const PackedDeconv2d& p, const float* in, int H, int W, float* out, float* scratch,
                  std::size_t scratch_floats) {
  const Deconv2dShape& s = p.shape;
  // Both paths read the pack and the input size, so both check them.
  if (p.weight_iokk.empty()) throw Error(ErrorKind::Internal, "deconv2d_f32: layer was not packed with deconv2d_pack");
  if (H <= 0 || W <= 0) throw Error(ErrorKind::BadInput, "deconv2d_f32: empty input");
  if (reference_mode()) {
    deconv2d_f32_ref(s, in, H, W, p.weight_iokk.data(), out);
    return;
  }
  const DeconvScratch plan = scratch_plan(p, H, W);
  if (!scratch || scratch_floats < plan.total())
    throw Error(ErrorKind::Internal, "deconv2d_f32: scratch of " + std::to_string(scratch ? scratch_floats : 0) +
                                         " floats, the optimized path needs deconv2d_scratch_floats() = " +
                                         std::to_string(plan.total()));
  const int Ho = s.out_h(H), Wo = s.out_w(W), k = s.k, st = s.stride, nb = plan.rows;
  float* band_in = scratch;                        // phase form (in_c, rows+1, W); taps form (in_c, rows, W)
  float* gemm_out = scratch + plan.band_in;        // phase form (out_c*s*s, rows, W+1); taps form (out_c*k*k, rows, W)
  float* gemm_scratch = gemm_out + plan.gemm_out;
  if (p.phase_form) {
    for (int b0 = 0; b0 <= H; b0 += nb)
      deconv_phase_band(p, in, H, W, b0, std::min(nb, H + 1 - b0), out, band_in, gemm_out, gemm_scratch, plan.gemm);
    return;
  }
  std::memset(out, 0, sizeof(float) * std::size_t(s.out_c) * Ho * Wo);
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
    conv2d_f32(p.gemm, xb, rows, W, Activation::None, gemm_out, gemm_scratch, plan.gemm);  // (out_c*k*k, rows, W)
    // col2im: tap (o, ky, kx) of input pixel (iy, ix) lands at (s*iy+ky, s*ix+kx).
    // One output channel per thread: taps of one channel overlap (k > s), of
    // different channels never.
#pragma omp parallel for schedule(static)
    for (int o = 0; o < s.out_c; ++o) {
      float* op = out + std::size_t(o) * Ho * Wo;
      for (int ky = 0; ky < k; ++ky)
        for (int kx = 0; kx < k; ++kx) {
          const float* cr = gemm_out + std::size_t((o * k + ky) * k + kx) * n;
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
