// The benchmarks' input: a smooth, textured frame, the same texture shifted
// by (dx, dy) px for the second frame (the peers' inputs are torch.roll of
// the first). Shared by bench/bench_raft.cpp and bench/peers/ss_raft_time.cpp
// so both time the same pixels.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "core/image.h"

namespace ss::bench {

inline ss::RgbImage textured_frame(int w, int h, int dx, int dy) {
  ss::RgbImage im;
  im.width = w;
  im.height = h;
  im.rgb.resize(std::size_t(w) * h * 3);  // (h, w, 3)
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        const double X = x - dx, Y = y - dy;
        const double v = 128 + 60 * std::sin(0.07 * X + 0.5 * c) * std::cos(0.05 * Y) + 40 * std::sin(0.013 * X * Y / 50);
        im.rgb[(std::size_t(y) * w + x) * 3 + c] = uint8_t(std::clamp(v, 0.0, 255.0));
      }
  return im;
}

}  // namespace ss::bench
