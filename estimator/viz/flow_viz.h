// Middlebury colour-wheel visualisation of optical flow (Baker et al., "A
// Database and Evaluation Methodology for Optical Flow", IJCV 2011): hue is
// the direction, saturation the magnitude relative to the largest one.
#pragma once
#include <array>
#include <vector>

#include "core/image.h"
#include "nn/tensor.h"

namespace ss::viz {

// The 55-entry wheel: red-yellow 15, yellow-green 6, green-cyan 4,
// cyan-blue 11, blue-magenta 13, magenta-red 6, as 0..255 RGB.
const std::vector<std::array<float, 3>>& color_wheel();

// The colour of one flow vector already divided by the normalising radius
// (|(u,v)| <= 1 inside the wheel; larger values are darkened by 0.75).
std::array<uint8_t, 3> flow_color(float u, float v);

// flow (2,H,W) -> RGB image. max_radius <= 0 normalises by the largest finite
// |f| in the field (Middlebury's convention); vectors that are NaN/Inf or
// larger than 1e9 (Middlebury's "unknown") are drawn black.
ss::RgbImage flow_to_rgb(const nn::Tensor& flow, float max_radius = 0.f);

}  // namespace ss::viz
