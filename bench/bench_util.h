// Inputs the benchmarks share: speed does not depend on the pixel values.
#pragma once
#include <random>

#include "models/interfaces.h"

namespace ss::bench {

// w x h of seeded uniform noise: texture everywhere.
inline ss::RgbImage random_frame(int w, int h, unsigned seed = 3) {
  ss::RgbImage img;
  img.width = w;
  img.height = h;
  img.rgb.resize(std::size_t(w) * h * 3);
  std::mt19937 g(seed);
  for (auto& v : img.rgb) v = uint8_t(g() & 255);
  return img;
}

}  // namespace ss::bench
