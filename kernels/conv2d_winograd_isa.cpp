// 3x3 stride-1 convolution by Winograd F(2x2, 3x3) (Lavin & Gray, 2016), on
// this ISA copy's GEMM micro-kernel. Compiled once per ISA.
//
// Each 2x2 output tile t reads a 4x4 input tile d_t. With
//   U = G g G^T      (4x4, per output/input channel pair; packed once)
//   V = B^T d_t B    (4x4, per input channel and tile)
//   Y = A^T M A,     M[xi] = sum_c U[xi][o][c] V[xi][c][t]   (xi = the 16 positions)
// the 16 position-wise products are 16 GEMMs of depth in_c over the tiles:
// 16 * in_c MACs per tile and output channel instead of the direct form's
// 4 * 9 * in_c, 2.25x fewer. The matrices (correlation form, as CNNs use):
//   B^T = [1 0 -1 0; 0 1 1 0; 0 -1 1 0; 0 1 0 -1]
//   G   = [1 0 0; 1/2 1/2 1/2; 1/2 -1/2 1/2; 0 0 1]
//   A^T = [1 1 1 0; 0 1 -1 -1]
// F(2x2, 3x3) is the variant whose fp32 error stays at the direct form's
// level (its transforms only add, subtract and halve); the tests hold it to
// the scalar reference at the same tolerance as the direct kernels.
//
// Work is split into chunks of kWinoTiles tiles (a multiple of the tile's NR
// columns), one chunk per task: input transform into the packed B layout of
// the micro-kernel, the 16 GEMMs, then the output transform with bias and
// activation straight into the output tensor. A chunk's V and M stay in L2.
#include <omp.h>

#include <algorithm>
#include <cstring>

#include "kernels/conv2d_internal.h"
#include "kernels/isa_kernels.h"
#include "kernels/simd_math.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

namespace {

constexpr int kWinoTiles = 2 * kConvNR;  // tiles per chunk: two B panels (NR and 4 NR measured the same within noise)

struct WinoPlan {
  int ho = 0, wo = 0, th = 0, tw = 0;  // output size, tile grid
  std::size_t tiles = 0;
  int chunks = 0;
  int mpad = 0;  // out_c rounded up to MR
  std::size_t v_floats = 0, m_floats = 0, row_floats = 0, per_thread = 0, thread_stride = 0, scratch_floats = 0;
};

WinoPlan wino_plan(const Conv2dShape& s, int H, int W) {
  WinoPlan p;
  p.ho = s.out_h(H);
  p.wo = s.out_w(W);
  if (p.ho <= 0 || p.wo <= 0) return p;
  p.th = (p.ho + 1) / 2;
  p.tw = (p.wo + 1) / 2;
  p.tiles = std::size_t(p.th) * p.tw;
  p.chunks = int((p.tiles + kWinoTiles - 1) / kWinoTiles);
  p.mpad = (s.out_c + kConvMR - 1) / kConvMR * kConvMR;
  p.v_floats = std::size_t(16) * s.in_c * kWinoTiles;  // [xi][panel][c][NR]
  p.m_floats = std::size_t(16) * p.mpad * kWinoTiles;  // [xi][o][tile]
  // Transform rows: 4 x (even, odd) input-row combinations of up to
  // kWinoTiles + 1 entries each, and 4 output rows of kWinoTiles.
  p.row_floats = std::size_t(8) * (kWinoTiles + 2) + 4 * kWinoTiles;
  p.per_thread = (p.v_floats + p.m_floats + p.row_floats + 15) / 16 * 16;
  const int t = std::min(p.chunks, kConvMaxThreads);
  p.thread_stride = p.per_thread + kConvThreadGapFloats;  // the same gap as the direct path (conv2d_internal.h)
  p.scratch_floats = p.thread_stride * std::size_t(std::max(0, t - 1)) + p.per_thread;
  return p;
}

// Activation over a run, with the same vector sigmoid/tanh as the GEMM's
// fused epilogue where the ISA has them.
void activate_run(Activation act, float* x, int n) {
  switch (act) {
    case Activation::None: return;
    case Activation::ReLU:
      for (int i = 0; i < n; ++i) x[i] = x[i] > 0.f ? x[i] : 0.f;
      return;
    default: break;
  }
  int i = 0;
#if SS_ISA_AVX512
  for (; i + 16 <= n; i += 16) {
    const __m512 v = _mm512_loadu_ps(x + i);
    _mm512_storeu_ps(x + i, act == Activation::Sigmoid ? f32_sigmoid_avx512(v) : f32_tanh_avx512(v));
  }
#elif SS_ISA_AVX2
  for (; i + 8 <= n; i += 8) {
    const __m256 v = _mm256_loadu_ps(x + i);
    _mm256_storeu_ps(x + i, act == Activation::Sigmoid ? f32_sigmoid_avx2(v) : f32_tanh_avx2(v));
  }
#endif
  for (; i < n; ++i) x[i] = apply_activation(act, x[i]);
}

// V of the tiles [t0, t0 + nt) for every input channel, in the micro-kernel's
// B layout: position xi, panel j = (t - t0) / NR, row c, lane (t - t0) % NR.
// Per channel and tile row, the four input rows are combined along y (B^T d)
// over the whole run, split into even and odd columns, and then combined
// along x (.. B) with unit-stride reads: tile tx reads padded columns 2tx ..
// 2tx + 3, i.e. even[tx], odd[tx], even[tx + 1], odd[tx + 1].
void input_transform(const Conv2dShape& s, const WinoPlan& pl, const float* in, int H, int W, std::size_t t0, int nt,
                     float* V, float* rows) {
  const int pad = s.pad_h;  // pad_h == pad_w (eligibility)
  const std::size_t HW = std::size_t(H) * W;
  const std::size_t xi_stride = std::size_t(s.in_c) * kWinoTiles;  // floats per position
  float* ev[4];
  float* od[4];
  for (int a = 0; a < 4; ++a) {
    ev[a] = rows + std::size_t(2 * a) * (kWinoTiles + 2);
    od[a] = rows + std::size_t(2 * a + 1) * (kWinoTiles + 2);
  }
  for (std::size_t t = t0; t < t0 + nt;) {
    const int ty = int(t / pl.tw), tx0 = int(t % pl.tw);
    const int tx1 = int(std::min<std::size_t>(pl.tw, tx0 + (t0 + nt - t)));  // this tile row's part of the chunk
    const int n = tx1 - tx0;
    const int lane0 = int(t - t0);
    const int y0 = 2 * ty - pad;
    for (int c = 0; c < s.in_c; ++c) {
      const float* plane = in + c * HW;
      // Column q of the run = input column 2*tx0 - pad + q, q in [0, 2n + 2).
      const int x0 = 2 * tx0 - pad;
      auto at = [&](int y, int x) -> float {
        return (y >= 0 && y < H && x >= 0 && x < W) ? plane[std::size_t(y) * W + x] : 0.f;
      };
      const bool inside = y0 >= 0 && y0 + 3 < H && x0 >= 0 && x0 + 2 * n + 1 < W;
      for (int j = 0; j <= n; ++j) {  // columns 2j (even) and 2j + 1 (odd) of the run
        float d[4][2];
        if (inside) {
          for (int q = 0; q < 4; ++q) {
            const float* r = plane + std::size_t(y0 + q) * W + x0 + 2 * j;
            d[q][0] = r[0];
            d[q][1] = r[1];
          }
        } else {
          for (int q = 0; q < 4; ++q) {
            d[q][0] = at(y0 + q, x0 + 2 * j);
            d[q][1] = at(y0 + q, x0 + 2 * j + 1);
          }
        }
        for (int e = 0; e < 2; ++e) {
          float* dst[4] = {e ? od[0] : ev[0], e ? od[1] : ev[1], e ? od[2] : ev[2], e ? od[3] : ev[3]};
          dst[0][j] = d[0][e] - d[2][e];
          dst[1][j] = d[1][e] + d[2][e];
          dst[2][j] = d[2][e] - d[1][e];
          dst[3][j] = d[1][e] - d[3][e];
        }
      }
      // Runs of tiles inside one B panel: there the lanes are contiguous.
      for (int k0 = 0; k0 < n;) {
        const int lane = lane0 + k0;
        const int run = std::min(n - k0, kConvNR - lane % kConvNR);
        float* v = V + std::size_t(lane / kConvNR) * s.in_c * kConvNR + std::size_t(c) * kConvNR + lane % kConvNR;
        for (int a = 0; a < 4; ++a) {
          const float* E = ev[a] + k0;
          const float* O = od[a] + k0;
          float* v0 = v + std::size_t(4 * a) * xi_stride;
          float* v1 = v0 + xi_stride;
          float* v2 = v1 + xi_stride;
          float* v3 = v2 + xi_stride;
          for (int k = 0; k < run; ++k) {
            v0[k] = E[k] - E[k + 1];
            v1[k] = O[k] + E[k + 1];
            v2[k] = E[k + 1] - O[k];
            v3[k] = O[k] - O[k + 1];
          }
        }
        k0 += run;
      }
    }
    t += n;
  }
}

// Y = A^T M A + bias, activated, into out for the tiles [t0, t0 + nt).
void output_transform(const PackedConv2d& p, const WinoPlan& pl, const float* M, std::size_t t0, int nt, Activation act,
                      float* out, float* rows) {
  const Conv2dShape& s = p.shape;
  const std::size_t xi_stride = std::size_t(pl.mpad) * kWinoTiles;
  float* y[4] = {rows, rows + kWinoTiles, rows + 2 * kWinoTiles, rows + 3 * kWinoTiles};  // y00 y01 y10 y11
  for (int o = 0; o < s.out_c; ++o) {
    const float* m = M + std::size_t(o) * kWinoTiles;
    const float b = p.bias[o];
    for (int k = 0; k < nt; ++k) {
      float t0r[4], t1r[4];  // A^T M: rows 0 and 1, per column j
      for (int j = 0; j < 4; ++j) {
        const float m0 = m[(0 + j) * xi_stride + k], m1 = m[(4 + j) * xi_stride + k];
        const float m2 = m[(8 + j) * xi_stride + k], m3 = m[(12 + j) * xi_stride + k];
        t0r[j] = m0 + m1 + m2;
        t1r[j] = m1 - m2 - m3;
      }
      y[0][k] = t0r[0] + t0r[1] + t0r[2] + b;
      y[1][k] = t0r[1] - t0r[2] - t0r[3] + b;
      y[2][k] = t1r[0] + t1r[1] + t1r[2] + b;
      y[3][k] = t1r[1] - t1r[2] - t1r[3] + b;
    }
    for (int q = 0; q < 4; ++q) activate_run(act, y[q], nt);
    float* op = out + std::size_t(o) * pl.ho * pl.wo;
    for (int k = 0; k < nt; ++k) {
      const std::size_t t = t0 + k;
      const int oy = 2 * int(t / pl.tw), ox = 2 * int(t % pl.tw);
      float* r0 = op + std::size_t(oy) * pl.wo + ox;
      const bool right = ox + 1 < pl.wo, below = oy + 1 < pl.ho;
      r0[0] = y[0][k];
      if (right) r0[1] = y[1][k];
      if (below) {
        r0[pl.wo] = y[2][k];
        if (right) r0[pl.wo + 1] = y[3][k];
      }
    }
  }
}

}  // namespace

std::size_t conv2d_winograd_scratch_floats_opt(const Conv2dShape& s, int H, int W) {
  return wino_plan(s, H, W).scratch_floats;
}

void conv2d_winograd_f32_opt(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out,
                             float* scratch) {
  const Conv2dShape& s = p.shape;
  const WinoPlan pl = wino_plan(s, H, W);
  const int nob = pl.mpad / kConvMR;
  const std::size_t K = std::size_t(s.in_c);
  const float* U = p.winograd.get();  // [xi][ob][c][MR]
  const int nt_threads = std::max(1, std::min({omp_get_max_threads(), kConvMaxThreads, pl.chunks}));
#pragma omp parallel num_threads(nt_threads)
  {
    float* V = scratch + std::size_t(omp_get_thread_num()) * pl.thread_stride;
    float* M = V + pl.v_floats;
    float* rows = M + pl.m_floats;
#pragma omp for schedule(static)
    for (int ch = 0; ch < pl.chunks; ++ch) {
      const std::size_t t0 = std::size_t(ch) * kWinoTiles;
      const int nt = int(std::min<std::size_t>(kWinoTiles, pl.tiles - t0));
      const int panels = (nt + kConvNR - 1) / kConvNR;
      input_transform(s, pl, in, H, W, t0, nt, V, rows);
      for (int xi = 0; xi < 16; ++xi) {
        const float* Vx = V + std::size_t(xi) * K * kWinoTiles;
        float* Mx = M + std::size_t(xi) * pl.mpad * kWinoTiles;
        for (std::size_t k0 = 0; k0 < K; k0 += kConvKC) {
          const int kc = int(std::min<std::size_t>(kConvKC, K - k0));
          for (int ob = 0; ob < nob; ++ob) {
            const float* A = U + ((std::size_t(xi) * nob + ob) * K + k0) * kConvMR;
            GemmTile t;
            t.ldb = kConvNR;
            t.ldc = kWinoTiles;
            t.mr = kConvMR;  // M has mpad rows: padded rows are computed (zero weights) and never read
            t.first = k0 == 0;
            t.last = true;   // no activation here: it follows the output transform
            t.act = Activation::None;
            for (int j = 0; j < panels; ++j) {
              t.nr = std::min(kConvNR, nt - j * kConvNR);
              f32_gemm_tile(kc, A, Vx + (std::size_t(j) * K + k0) * kConvNR,
                            Mx + std::size_t(ob) * kConvMR * kWinoTiles + std::size_t(j) * kConvNR, t);
            }
          }
        }
      }
      output_transform(p, pl, M, t0, nt, act, out, rows);
    }
  }
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
