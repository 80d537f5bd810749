// Winograd convolutions (Lavin & Gray, 2016) on this ISA copy's GEMM
// micro-kernel, compiled once per ISA: F(2x2, 3x3) for 3x3 stride-1 layers,
// and the one-dimensional F(2, 5) for RAFT-large's 1x5 / 5x1 SepConvGRU.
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
// F(2, 5) along one axis (points 0, 1, -1, 2, -2, inf; 6 products per 2
// outputs instead of 10, so 1.67x fewer):
//   B^T = [4 0 -5 0 1 0; 0 -4 -4 1 1 0; 0 4 -4 -1 1 0; 0 -2 -1 2 1 0; 0 2 -1 -2 1 0; 0 4 0 -5 0 1]
//   G   = [1/4 0 0 0 0; -1/6 -1/6 -1/6 -1/6 -1/6; -1/6 1/6 -1/6 1/6 -1/6;
//          1/24 1/12 1/6 1/3 2/3; 1/24 -1/12 1/6 -1/3 2/3; 0 0 0 0 1]
//   A^T = [1 1 1 1 1 0; 0 1 -1 2 -2 1]
// (A^T and G as the Toom-Cook construction gives them for these points; B^T
// solved in rational arithmetic from the exactness conditions
// sum_t A^T[i][t] G[t][k] B^T[t][j] = [j == i + k]. Its larger entries round
// more than F(2x2, 3x3)'s; the kernel tests hold both forms to the same
// reduction tolerance against the scalar reference.)
// Its tiles are 1x2 outputs for 1x5 and 2x1 for 5x1.
//
// Work is split into chunks of kWinoTiles tiles (a multiple of the tile's NR
// columns), one chunk per task: input transform into the packed B layout of
// the micro-kernel, the 16 (or 6) GEMMs, then the output transform with bias and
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

enum class WinoKind { K3x3, Row5, Col5 };  // F(2x2,3x3); F(2,5) along x (1x5); along y (5x1)

WinoKind wino_kind(const Conv2dShape& s) {
  if (s.kh == 3) return WinoKind::K3x3;
  return s.kh == 1 ? WinoKind::Row5 : WinoKind::Col5;
}

struct WinoPlan {
  WinoKind kind = WinoKind::K3x3;
  int positions = 16;                  // 4x4, or 6 for F(2, 5)
  int ho = 0, wo = 0, th = 0, tw = 0;  // output size, tile grid
  std::size_t tiles = 0;
  int chunks = 0;
  int mpad = 0;  // out_c rounded up to MR
  std::size_t v_floats = 0, m_floats = 0, row_floats = 0, per_thread = 0, thread_stride = 0, scratch_floats = 0;
};

WinoPlan wino_plan(const Conv2dShape& s, int H, int W) {
  WinoPlan p;
  p.kind = wino_kind(s);
  p.positions = p.kind == WinoKind::K3x3 ? 16 : 6;
  p.ho = s.out_h(H);
  p.wo = s.out_w(W);
  if (p.ho <= 0 || p.wo <= 0) return p;
  p.th = p.kind == WinoKind::Row5 ? p.ho : (p.ho + 1) / 2;
  p.tw = p.kind == WinoKind::Col5 ? p.wo : (p.wo + 1) / 2;
  p.tiles = std::size_t(p.th) * p.tw;
  p.chunks = int((p.tiles + kWinoTiles - 1) / kWinoTiles);
  p.mpad = (s.out_c + kConvMR - 1) / kConvMR * kConvMR;
  p.v_floats = std::size_t(p.positions) * s.in_c * kWinoTiles;  // [xi][panel][c][NR]
  p.m_floats = std::size_t(p.positions) * p.mpad * kWinoTiles;  // [xi][o][tile]
  // Transform rows: 4 x (even, odd) input-row combinations of up to
  // kWinoTiles + 1 entries each (F(2,5): 2 x kWinoTiles + 3, or a zero row),
  // and 4 output rows of kWinoTiles.
  // F(2x2,3x3) also keeps its four padded input rows of 2 kWinoTiles + 2.
  p.row_floats = std::size_t(8) * (kWinoTiles + 2) + 4 * (2 * kWinoTiles + 2);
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

// The element loops of the transforms, as functions of __restrict
// parameters: GCC honours restrict on parameters, not on block-scope
// pointers, and without it every one of these loops stayed scalar (perf:
// vmovss stores, the transforms at 0.5-0.7x of the GEMM's time).

// B^T d along y for a run of column pairs: rows r0..r3 -> even/odd parts e*, o*.
void wino_rows_y(int n, const float* __restrict r0, const float* __restrict r1, const float* __restrict r2,
                 const float* __restrict r3, float* __restrict e0, float* __restrict e1, float* __restrict e2,
                 float* __restrict e3, float* __restrict o0, float* __restrict o1, float* __restrict o2,
                 float* __restrict o3) {
  for (int j = 0; j < n; ++j) {
    const float a0 = r0[2 * j], a1 = r1[2 * j], a2 = r2[2 * j], a3 = r3[2 * j];
    const float b0 = r0[2 * j + 1], b1 = r1[2 * j + 1], b2 = r2[2 * j + 1], b3 = r3[2 * j + 1];
    e0[j] = a0 - a2, e1[j] = a1 + a2, e2[j] = a2 - a1, e3[j] = a1 - a3;
    o0[j] = b0 - b2, o1[j] = b1 + b2, o2[j] = b2 - b1, o3[j] = b1 - b3;
  }
}

// .. B along x: four positions of one row a of the 4x4 V.
void wino_cols_x(int n, const float* __restrict E, const float* __restrict O, float* __restrict v0,
                 float* __restrict v1, float* __restrict v2, float* __restrict v3) {
  for (int k = 0; k < n; ++k) {
    v0[k] = E[k] - E[k + 1];
    v1[k] = O[k] + E[k + 1];
    v2[k] = E[k + 1] - O[k];
    v3[k] = O[k] - O[k + 1];
  }
}

// A^T M A + b for a run of tiles; m holds position xi at m + xi * xs.
void wino_out_2x2(int n, const float* __restrict m, std::size_t xs, float b, float* __restrict y00,
                  float* __restrict y01, float* __restrict y10, float* __restrict y11) {
  for (int k = 0; k < n; ++k) {
    float t0r[4], t1r[4];  // A^T M: rows 0 and 1, per column j
    for (int j = 0; j < 4; ++j) {
      const float m0 = m[(0 + j) * xs + k], m1 = m[(4 + j) * xs + k];
      const float m2 = m[(8 + j) * xs + k], m3 = m[(12 + j) * xs + k];
      t0r[j] = m0 + m1 + m2;
      t1r[j] = m1 - m2 - m3;
    }
    y00[k] = t0r[0] + t0r[1] + t0r[2] + b;
    y01[k] = t0r[1] - t0r[2] - t0r[3] + b;
    y10[k] = t1r[0] + t1r[1] + t1r[2] + b;
    y11[k] = t1r[1] - t1r[2] - t1r[3] + b;
  }
}

// Two output rows of whole 2x2 tiles: interleaves (a, b) into r0 and (c, d) into r1.
void wino_store_2x2(int n, const float* __restrict a, const float* __restrict b, const float* __restrict c,
                    const float* __restrict d, float* __restrict r0, float* __restrict r1) {
  for (int j = 0; j < n; ++j) {
    r0[2 * j] = a[j], r0[2 * j + 1] = b[j];
    r1[2 * j] = c[j], r1[2 * j + 1] = d[j];
  }
}

void wino_store_pairs(int n, const float* __restrict a, const float* __restrict b, float* __restrict r) {
  for (int j = 0; j < n; ++j) r[2 * j] = a[j], r[2 * j + 1] = b[j];
}

// F(2, 5): B^T d for a run of tiles.
void wino_in_f25(int n, const float* __restrict d0, const float* __restrict d1, const float* __restrict d2,
                 const float* __restrict d3, const float* __restrict d4, const float* __restrict d5,
                 float* __restrict v0, float* __restrict v1, float* __restrict v2, float* __restrict v3,
                 float* __restrict v4, float* __restrict v5) {
  for (int k = 0; k < n; ++k) {
    v0[k] = 4.f * d0[k] - 5.f * d2[k] + d4[k];
    v1[k] = -4.f * (d1[k] + d2[k]) + d3[k] + d4[k];
    v2[k] = 4.f * (d1[k] - d2[k]) - d3[k] + d4[k];
    v3[k] = 2.f * (d3[k] - d1[k]) - d2[k] + d4[k];
    v4[k] = 2.f * (d1[k] - d3[k]) - d2[k] + d4[k];
    v5[k] = 4.f * d1[k] - 5.f * d3[k] + d5[k];
  }
}

// F(2, 5): A^T M + b for a run of tiles.
void wino_out_f25(int n, const float* __restrict m, std::size_t xs, float b, float* __restrict y0,
                  float* __restrict y1) {
  for (int k = 0; k < n; ++k) {
    const float m0 = m[k], m1 = m[xs + k], m2 = m[2 * xs + k], m3 = m[3 * xs + k], m4 = m[4 * xs + k],
                m5 = m[5 * xs + k];
    y0[k] = m0 + m1 + m2 + m3 + m4 + b;
    y1[k] = m1 - m2 + 2.f * (m3 - m4) + m5 + b;
  }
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
    // Columns [x0, x0 + span) of the run: tile tx0 + k reads 2k .. 2k + 3.
    const int x0 = 2 * tx0 - pad, span = 2 * n + 2;
    const int lo = std::clamp(-x0, 0, span), hi = std::clamp(W - x0, lo, span);  // in-image part [lo, hi)
    for (int c = 0; c < s.in_c; ++c) {
      const float* plane = in + c * HW;
      // The four input rows over the run, zero outside the image, so the
      // loops below have no branches.
      float* R[4];
      for (int q = 0; q < 4; ++q) {
        R[q] = rows + std::size_t(8) * (kWinoTiles + 2) + std::size_t(q) * (2 * kWinoTiles + 2);
        const int y = y0 + q;
        if (y < 0 || y >= H) {
          std::memset(R[q], 0, sizeof(float) * span);
          continue;
        }
        const float* src = plane + std::size_t(y) * W + x0;
        for (int i = 0; i < lo; ++i) R[q][i] = 0.f;
        std::memcpy(R[q] + lo, src + lo, sizeof(float) * (hi - lo));
        for (int i = hi; i < span; ++i) R[q][i] = 0.f;
      }
      wino_rows_y(n + 1, R[0], R[1], R[2], R[3], ev[0], ev[1], ev[2], ev[3], od[0], od[1], od[2], od[3]);
      // Runs of tiles inside one B panel: there the lanes are contiguous.
      for (int k0 = 0; k0 < n;) {
        const int lane = lane0 + k0;
        const int run = std::min(n - k0, kConvNR - lane % kConvNR);
        float* v = V + std::size_t(lane / kConvNR) * s.in_c * kConvNR + std::size_t(c) * kConvNR + lane % kConvNR;
        for (int a = 0; a < 4; ++a) {
          float* v0 = v + std::size_t(4 * a) * xi_stride;
          wino_cols_x(run, ev[a] + k0, od[a] + k0, v0, v0 + xi_stride, v0 + 2 * xi_stride, v0 + 3 * xi_stride);
        }
        k0 += run;
      }
    }
    t += n;
  }
}

// Where each tile of a chunk lands in an output plane: the offset of its
// first output and whether its second column / row is inside (odd sizes).
struct TileSpots {
  int off[kWinoTiles];
  bool right[kWinoTiles], below[kWinoTiles];
};

// tile_w, tile_h: output pixels a tile covers along x and y (2 or 1).
void tile_spots(const WinoPlan& pl, std::size_t t0, int nt, int tile_w, int tile_h, TileSpots& ts) {
  int ty = int(t0 / pl.tw), tx = int(t0 % pl.tw);
  for (int k = 0; k < nt; ++k) {
    const int oy = tile_h * ty, ox = tile_w * tx;
    ts.off[k] = oy * pl.wo + ox;
    ts.right[k] = tile_w == 2 && ox + 1 < pl.wo;
    ts.below[k] = tile_h == 2 && oy + 1 < pl.ho;
    if (++tx == pl.tw) tx = 0, ++ty;
  }
}

// Y = A^T M A + bias, activated, into out for the tiles [t0, t0 + nt).
void output_transform(const PackedConv2d& p, const WinoPlan& pl, const float* M, std::size_t t0, int nt, Activation act,
                      float* out, float* rows) {
  const Conv2dShape& s = p.shape;
  const std::size_t xs = std::size_t(pl.mpad) * kWinoTiles;
  float* y00 = rows;
  float* y01 = rows + kWinoTiles;
  float* y10 = rows + 2 * kWinoTiles;
  float* y11 = rows + 3 * kWinoTiles;
  for (int o = 0; o < s.out_c; ++o) {
    const float* m = M + std::size_t(o) * kWinoTiles;
    const float b = p.bias[o];
    wino_out_2x2(nt, m, xs, b, y00, y01, y10, y11);
    activate_run(act, y00, nt);
    activate_run(act, y01, nt);
    activate_run(act, y10, nt);
    activate_run(act, y11, nt);
    float* op = out + std::size_t(o) * pl.ho * pl.wo;
    // Per tile row of the chunk: whole 2x2 tiles are two interleaving
    // stores without branches; only a last column or row of an odd size
    // takes the checked path.
    for (int k0 = 0; k0 < nt;) {
      const std::size_t t = t0 + k0;
      const int ty = int(t / pl.tw), tx0 = int(t % pl.tw);
      const int n = std::min(nt - k0, pl.tw - tx0);
      float* r0 = op + std::size_t(2 * ty) * pl.wo + 2 * tx0;
      const bool below = 2 * ty + 1 < pl.ho;
      const int whole = std::min(n, (pl.wo - 2 * tx0) / 2);  // tiles with both columns inside
      if (below)
        wino_store_2x2(whole, y00 + k0, y01 + k0, y10 + k0, y11 + k0, r0, r0 + pl.wo);
      else
        wino_store_pairs(whole, y00 + k0, y01 + k0, r0);
      for (int j = whole; j < n; ++j) {  // the odd last column: its left output only
        r0[2 * j] = y00[k0 + j];
        if (below) r0[pl.wo + 2 * j] = y10[k0 + j];
      }
      k0 += n;
    }
  }
}

// F(2, 5): V of the tiles [t0, t0 + nt) in the B layout, as input_transform.
// Row5 (1x5): tile (y, tx) reads columns 2tx - pad + q, q = 0..5, of row y:
// even[tx + q/2] or odd[tx + q/2] of the row split by column parity. Col5
// (5x1): tile (ty, x) reads rows 2ty - pad + q of column x: whole input rows,
// unit stride along the run of tiles.
void input_transform_f25(const Conv2dShape& s, const WinoPlan& pl, const float* in, int H, int W, std::size_t t0,
                         int nt, float* V, float* rows) {
  const bool row5 = pl.kind == WinoKind::Row5;
  const int pad = row5 ? s.pad_w : s.pad_h;
  const std::size_t HW = std::size_t(H) * W;
  const std::size_t xs = std::size_t(s.in_c) * kWinoTiles;  // floats per position
  float* E = rows;                       // Row5: even columns, n + 3
  float* O = rows + (kWinoTiles + 3);    // Row5: odd columns, n + 3
  float* zero = rows;                    // Col5: a zero row of kWinoTiles
  if (!row5) std::memset(zero, 0, sizeof(float) * kWinoTiles);
  for (std::size_t t = t0; t < t0 + nt;) {
    const int ty = int(t / pl.tw), tx0 = int(t % pl.tw);
    const int n = int(std::min<std::size_t>(pl.tw - tx0, t0 + nt - t));
    const int lane0 = int(t - t0);
    for (int c = 0; c < s.in_c; ++c) {
      const float* plane = in + c * HW;
      const float* d[6];
      if (row5) {
        const float* row = plane + std::size_t(ty) * W;
        const int x0 = 2 * tx0 - pad;
        // Interior columns without bounds checks; only the two ends pad.
        const int jlo = std::min(n + 3, std::max(0, (-x0 + 1) / 2));              // first j with x0 + 2j >= 0
        const int jhi = std::max(jlo, std::min(n + 3, (W - 1 - x0) / 2));       // first j with x0 + 2j + 1 >= W
        for (int j = 0; j < jlo; ++j) {
          const int xe = x0 + 2 * j, xo = xe + 1;
          E[j] = xe >= 0 && xe < W ? row[xe] : 0.f;
          O[j] = xo >= 0 && xo < W ? row[xo] : 0.f;
        }
        const float* rr = row + x0;
        for (int j = jlo; j < jhi; ++j) E[j] = rr[2 * j], O[j] = rr[2 * j + 1];
        for (int j = jhi; j < n + 3; ++j) {
          const int xe = x0 + 2 * j, xo = xe + 1;
          E[j] = xe >= 0 && xe < W ? row[xe] : 0.f;
          O[j] = xo >= 0 && xo < W ? row[xo] : 0.f;
        }
        d[0] = E, d[1] = O, d[2] = E + 1, d[3] = O + 1, d[4] = E + 2, d[5] = O + 2;
      } else {
        for (int q = 0; q < 6; ++q) {
          const int y = 2 * ty - pad + q;
          d[q] = y >= 0 && y < H ? plane + std::size_t(y) * W + tx0 : zero;
        }
      }
      for (int k0 = 0; k0 < n;) {
        const int lane = lane0 + k0;
        const int run = std::min(n - k0, kConvNR - lane % kConvNR);
        float* v = V + std::size_t(lane / kConvNR) * s.in_c * kConvNR + std::size_t(c) * kConvNR + lane % kConvNR;
        float* v0 = v;
        wino_in_f25(run, d[0] + k0, d[1] + k0, d[2] + k0, d[3] + k0, d[4] + k0, d[5] + k0, v0, v0 + xs, v0 + 2 * xs,
                    v0 + 3 * xs, v0 + 4 * xs, v0 + 5 * xs);
        k0 += run;
      }
    }
    t += n;
  }
}

// F(2, 5): Y = A^T M + bias, activated, into out.
void output_transform_f25(const PackedConv2d& p, const WinoPlan& pl, const float* M, std::size_t t0, int nt,
                          Activation act, float* out, float* rows) {
  const Conv2dShape& s = p.shape;
  const bool row5 = pl.kind == WinoKind::Row5;
  const std::size_t xs = std::size_t(pl.mpad) * kWinoTiles;
  TileSpots ts;
  tile_spots(pl, t0, nt, row5 ? 2 : 1, row5 ? 1 : 2, ts);
  float* y0 = rows;
  float* y1 = rows + kWinoTiles;
  for (int o = 0; o < s.out_c; ++o) {
    const float* m = M + std::size_t(o) * kWinoTiles;
    const float b = p.bias[o];
    wino_out_f25(nt, m, xs, b, y0, y1);
    activate_run(act, y0, nt);
    activate_run(act, y1, nt);
    float* op = out + std::size_t(o) * pl.ho * pl.wo;
    if (row5) {
      for (int k = 0; k < nt; ++k) {
        float* r = op + ts.off[k];
        r[0] = y0[k];
        if (ts.right[k]) r[1] = y1[k];
      }
    } else {
      for (int k = 0; k < nt; ++k) {
        float* r = op + ts.off[k];
        r[0] = y0[k];
        if (ts.below[k]) r[pl.wo] = y1[k];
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
      if (pl.kind == WinoKind::K3x3)
        input_transform(s, pl, in, H, W, t0, nt, V, rows);
      else
        input_transform_f25(s, pl, in, H, W, t0, nt, V, rows);
      for (int xi = 0; xi < pl.positions; ++xi) {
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
      if (pl.kind == WinoKind::K3x3)
        output_transform(p, pl, M, t0, nt, act, out, rows);
      else
        output_transform_f25(p, pl, M, t0, nt, act, out, rows);
    }
  }
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
