// The image type every layer above kernels/ passes around: decoded frames,
// network inputs, pictures. It lives here, below the models, so that image
// I/O and drawing do not depend on the model interface.
#pragma once
#include <cstdint>
#include <vector>

namespace ss {

// 8-bit RGB, row-major HWC, channels in R,G,B order. Models do their own
// normalisation (RAFT: 2*(x/255)-1; blur net: BGR minus mean).
struct RgbImage {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // (height, width, 3)
};

}  // namespace ss
