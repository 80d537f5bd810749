// Independent references in Eigen for the kernel tests: a GEMM, and a 2-D
// convolution with the contract of kernels/conv2d.h (PyTorch Conv2d:
// cross-correlation, OIHW weights, zero padding, stride; optional bias; the
// four fused activations; Conv2dShape has no dilation or groups, so neither
// has this). Our own scalar references are loops written by the same hands as
// the optimized kernels; these share none of their code or index arithmetic,
// so an auditor can trust a kernel that matches both.
//
// The convolution is a sum of one GEMM per kernel tap, out += W_tap * X_tap,
// where X_tap is the input seen through an Eigen strided view (the stride as
// the view's inner and outer strides, the padding as the output rectangle the
// tap reaches): not the direct loop of conv2d_f32_ref, not the im2col or
// Winograd forms of the optimized path.
//
// Everything is computed in double and rounded to float once at the end, so
// the reference's own error (about 1e-16 relative to the sum of |terms|) is
// negligible beside any fp32 kernel's, and a test's tolerance only has to
// cover the kernel's accumulation.
#pragma once
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "kernels/conv2d.h"

namespace ss::test::eigen_ref {

using MatrixXfR = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MatrixXdR = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowsView = Eigen::Map<const MatrixXfR, 0, Eigen::OuterStride<>>;
using StridedView = Eigen::Map<const MatrixXfR, 0, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>>;

// A rows x cols row-major float matrix whose rows are `ld` floats apart.
inline RowsView rows_view(const float* p, int rows, int cols, std::size_t ld) {
  return RowsView(p, rows, cols, Eigen::OuterStride<>(Eigen::Index(ld)));
}

// C (M x N) = A (M x K, rows lda apart) * B (K x N, rows ldb apart), in double.
inline MatrixXdR gemm(const float* A, int M, int K, std::size_t lda, const float* B, int N, std::size_t ldb) {
  return rows_view(A, M, K, lda).cast<double>() * rows_view(B, K, N, ldb).cast<double>();
}

inline double activate(kernels::Activation act, double v) {
  switch (act) {
    case kernels::Activation::ReLU: return v > 0 ? v : 0;
    case kernels::Activation::Sigmoid: return 1 / (1 + std::exp(-v));
    case kernels::Activation::Tanh: return std::tanh(v);
    case kernels::Activation::None: break;
  }
  return v;
}

struct Conv2dResult {
  std::vector<float> out;      // (out_c, Ho, Wo): act(conv(in) + bias)
  std::vector<float> abs_sum;  // (out_c, Ho, Wo): |bias| + sum of |in * w| over the taps inside the image
};

namespace detail {

// The outputs y in [0, n_out) whose tap lands inside [0, n_in): y * stride +
// offset in [0, n_in), offset = tap - pad. Returns [lo, hi), empty as lo >= hi.
inline void tap_range(int offset, int stride, int n_in, int n_out, int& lo, int& hi) {
  lo = offset >= 0 ? 0 : (-offset + stride - 1) / stride;
  hi = n_in - 1 - offset < 0 ? 0 : std::min(n_out, (n_in - 1 - offset) / stride + 1);
}

}  // namespace detail

// in (in_c, H, W), weight_oihw (out_c, in_c, kh, kw), bias (out_c) or null.
inline Conv2dResult conv2d(const kernels::Conv2dShape& s, const float* in, int H, int W, const float* weight_oihw,
                           const float* bias, kernels::Activation act) {
  const int Ho = s.out_h(H), Wo = s.out_w(W), P = Ho * Wo;
  const int taps = s.kh * s.kw;
  MatrixXdR acc = MatrixXdR::Zero(s.out_c, P), abs_acc = MatrixXdR::Zero(s.out_c, P);
  if (bias) {
    const Eigen::Map<const Eigen::VectorXf> b(bias, s.out_c);
    acc.colwise() += b.cast<double>();
    abs_acc.colwise() += b.cast<double>().cwiseAbs();
  }
  MatrixXdR X(s.in_c, P);  // one tap's view of the input: row c is channel c at the output positions
  for (int ky = 0; ky < s.kh; ++ky)
    for (int kx = 0; kx < s.kw; ++kx) {
      int y0, y1, x0, x1;
      detail::tap_range(ky - s.pad_h, s.stride_h, H, Ho, y0, y1);
      detail::tap_range(kx - s.pad_w, s.stride_w, W, Wo, x0, x1);
      if (y0 >= y1 || x0 >= x1) continue;  // the tap only ever sees padding
      X.setZero();
      for (int c = 0; c < s.in_c; ++c) {
        const float* corner =
            in + (std::size_t(c) * H + (y0 * s.stride_h + ky - s.pad_h)) * W + (x0 * s.stride_w + kx - s.pad_w);
        const StridedView seen(corner, y1 - y0, x1 - x0,
                               Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(Eigen::Index(s.stride_h) * W, s.stride_w));
        Eigen::Map<MatrixXdR> plane(X.row(c).data(), Ho, Wo);
        plane.block(y0, x0, y1 - y0, x1 - x0) = seen.cast<double>();
      }
      // W_tap (out_c x in_c): element (o, c) of the OIHW array at this tap.
      const StridedView w_tap(weight_oihw + ky * s.kw + kx, s.out_c, s.in_c,
                              Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(Eigen::Index(s.in_c) * taps, taps));
      acc.noalias() += w_tap.cast<double>() * X;
      abs_acc.noalias() += w_tap.cast<double>().cwiseAbs() * X.cwiseAbs();
    }
  Conv2dResult r;
  r.out.resize(std::size_t(s.out_c) * P);
  r.abs_sum.resize(r.out.size());
  for (int o = 0; o < s.out_c; ++o)
    for (int p = 0; p < P; ++p) {
      r.out[std::size_t(o) * P + p] = float(activate(act, acc(o, p)));
      r.abs_sum[std::size_t(o) * P + p] = float(abs_acc(o, p));
    }
  return r;
}

}  // namespace ss::test::eigen_ref
