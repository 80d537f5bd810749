// Visualisation of a per-pixel linear blur field K = (kx, ky), kx >= 0.
// K is defined modulo pi (K and -K are the same blur), so direction maps to
// hue over HALF a turn: 0 deg (horizontal) is red, 45 deg yellow-green,
// 90 deg (vertical, either sign of ky) cyan, 135 deg blue-violet, and 180 deg
// is red again. Length maps to value (black = sharp, full brightness at
// max_len). A panel on the right holds the key: a disc coloured by the same
// map (its opposite points agree, as they must) and the length scale.
#pragma once
#include <array>

#include "core/image.h"
#include "nn/tensor.h"

namespace ss::viz {

// Colour of one blur vector: hue from its direction modulo pi, value
// min(1, |K| / max_len), full saturation. Non-finite K is drawn mid grey.
std::array<uint8_t, 3> blur_color(float kx, float ky, float max_len);

// blur (2,H,W) -> RGB image (H, W + key panel). max_len <= 0 picks
// max(4, the 99th percentile of |K|) rounded up to a whole px. arrows: a
// white segment of the blur's own extent (centred, undirected since K is
// modulo pi) every `arrow_step` px.
ss::RgbImage blur_to_rgb(const nn::Tensor& blur, float max_len = 0.f, bool arrows = false, int arrow_step = 24);
// A copy of a blur field with its NaN ("not measured", the flow-guided
// source) drawn as no blur.
nn::Tensor blur_for_display(const nn::Tensor& blur);

// The two halves of blur_to_rgb, for layouts that scale the field but not the
// key: the field alone (H, W), and the key panel (max(height, 150), 120).
ss::RgbImage blur_field_rgb(const nn::Tensor& blur, float max_len = 0.f, bool arrows = false, int arrow_step = 24);
ss::RgbImage blur_key_rgb(float max_len, int height);

// The length that max_len <= 0 resolves to for this field.
float blur_auto_max_len(const nn::Tensor& blur);

}  // namespace ss::viz
