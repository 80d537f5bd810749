// Helpers the synth tests share.
#pragma once
#include "estimator/synth/synth.h"

namespace ss::test {

// A W x H spec with nothing moving and no noise: each test sets the one
// thing it checks.
inline est::SynthSpec still_spec(int W, int H) {
  est::SynthSpec s;
  s.width = W;
  s.height = H;
  s.noise = false;
  s.pan_x = s.pan_y = 0;
  s.frames = 2;
  return s;
}

}  // namespace ss::test
