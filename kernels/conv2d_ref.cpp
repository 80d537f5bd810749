// Plain scalar reference convolution: PyTorch Conv2d (cross-correlation, OIHW,
// zero padding) as a direct loop. Ground truth of the kernel tests.
#include <cmath>
#include <cstddef>

#include "kernels/conv2d.h"
#include "kernels/conv2d_internal.h"

namespace ss::kernels {

void conv2d_f32_ref(const Conv2dShape& s, const float* in, int H, int W, const float* weight_oihw, const float* bias,
                    Activation act, float* out) {
  const int Ho = s.out_h(H), Wo = s.out_w(W);
  for (int o = 0; o < s.out_c; ++o)
    for (int y = 0; y < Ho; ++y)
      for (int x = 0; x < Wo; ++x) {
        float acc = bias ? bias[o] : 0.f;
        for (int c = 0; c < s.in_c; ++c)
          for (int ky = 0; ky < s.kh; ++ky) {
            const int iy = y * s.stride_h + ky - s.pad_h;
            if (iy < 0 || iy >= H) continue;
            for (int kx = 0; kx < s.kw; ++kx) {
              const int ix = x * s.stride_w + kx - s.pad_w;
              if (ix < 0 || ix >= W) continue;
              acc += in[(std::size_t(c) * H + iy) * W + ix] *
                     weight_oihw[((std::size_t(o) * s.in_c + c) * s.kh + ky) * s.kw + kx];
            }
          }
        out[(std::size_t(o) * Ho + y) * Wo + x] = apply_activation(act, acc);
      }
}

}  // namespace ss::kernels
