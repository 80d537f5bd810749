// Synthetic clips with a known exposure fraction alpha.
//
// Scene: a sharp source image seen by a camera that pans, zooms and rotates,
// plus textured discs moving independently on top. Times are in frame
// intervals: frame i opens its shutter at t = i and closes it at t = i + alpha.
// The content point q of the source appears in the output at
//     p(t) = c_out + d(t) + m(t) R(theta(t)) (q - c_src) * base_scale
// with d(t) = v (t + accel t^2 / 2), m(t) = exp(zoom t), theta(t) = rot t.
// Each frame is the mean, in linear light, of n sub-frames at
// t = i + alpha (j + 0.5) / n, with n chosen so that no pixel moves by 0.5 px
// or more between adjacent sub-frames (from the largest speed in the clip),
// then Poisson-Gaussian sensor noise, the sRGB curve and 8-bit rounding.
// Sampling is our own bilinear interpolation with edge clamping.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/image.h"
#include "nn/tensor.h"

namespace ss::est {

struct SynthObject {
  double x0 = 0, y0 = 0;    // centre at t = 0, output px
  double vx = 0, vy = 0;    // px / frame
  double ax = 0, ay = 0;    // px / frame^2
  double radius = 40;       // px
  double tex_x = 0, tex_y = 0;  // texture origin in the source (source px)
};

struct SynthSpec {
  int width = 640, height = 480;
  int frames = 12;          // output frames (after tampering)
  double fps = 15;
  double alpha = 0.24;      // exposure fraction of the rendered frames
  uint64_t seed = 1;
  // Camera: content velocity (px/frame), relative velocity change per frame,
  // zoom (log-scale per frame), rotation (deg per frame).
  double pan_x = 10, pan_y = 0, accel = 0, zoom = 0, rotation_deg = 0;
  std::vector<SynthObject> objects;
  // Sensor: electrons at full white, read noise (electrons). noise=false
  // gives the exact linear-light average through the sRGB curve.
  bool noise = true;
  double full_well = 4000, read_noise = 3;
  // Tampering: drop > 1 keeps every drop-th rendered frame (alpha' = alpha/drop,
  // fps' = fps/drop); duplicate > 0 repeats every duplicate-th frame;
  // insert_blended > 0 inserts the 50/50 blend of frames k and k+1 after every
  // insert_blended-th frame.
  int drop = 1, duplicate = 0, insert_blended = 0;
  // duplicate_to > duplicate_from: --duplicate repeats only rendered frames k
  // with duplicate_from <= k < duplicate_to (a segment); else the whole clip.
  int duplicate_from = 0, duplicate_to = 0;
  // Interpolation over a segment: after every rendered frame k with
  // interp_from <= k < interp_to (and k + 1 < frames), interp_factor - 1
  // frames at fractions j / interp_factor of the way to frame k + 1 are
  // inserted, so those pairs have alpha' = alpha * interp_factor. Blend: the
  // weighted average of the two 8-bit frames (two copies of every edge, as a
  // frame-rate converter without motion does); Warp: both frames moved along
  // the RAFT flow between them (warp_interpolate below). 1: off.
  enum class Interp { Blend, Warp };
  int interp_factor = 1, interp_from = 0, interp_to = 0;
  Interp interp_method = Interp::Blend;
  // Deletion over a segment: between output frames k and k+1 with
  // delete_from <= k < delete_to, delete_factor rendered frames pass instead
  // of one (delete_factor - 1 of every delete_factor frames deleted), so
  // those pairs have alpha' = alpha / delete_factor; the others keep alpha.
  // delete_factor 1: off. The truth lists the pairs (tampered_pairs).
  int delete_factor = 1, delete_from = 0, delete_to = 0;
  // Rendered time (in frame intervals) of output frame k, before duplicates
  // and blends are inserted.
  double time_of(int k) const;
  // Electronic stabilisation: every frame is translated AFTER its exposure
  // by the camera pan at its mid-exposure time, so the content stays in place
  // from frame to frame while the blur of the pan during the exposure
  // remains. The flow then no longer describes the motion during the
  // exposure: no alpha can be measured, and the right answer is a verdict.
  bool stabilise = false;
  // Beyond its edges the photo continues as its mirror image, so a long pan
  // never reaches the repeated border (which has no texture). Changes no
  // motion, only what is seen.
  bool mirror_photo = false;
  // Hand-held shake: the camera position gets a smooth random offset, per
  // axis a sum of three sinusoids at 1-8 Hz (hand tremor and sway) with
  // seeded phases and amplitudes summing to `shake` px (so it stays within
  // +-shake of its mean, 2 * shake of where frame 0 saw it). Sub-frames follow it, so
  // each frame's blur is the true curved path, and the velocity changes both
  // between and within exposures.
  double shake = 0;
  // Rolling shutter: row y opens its exposure rolling_shutter * y / height
  // frame intervals after row 0 (readout time as a fraction of the frame
  // interval, 0 = global shutter).
  double rolling_shutter = 0;
  // Camera processing after the sensor noise, on the tone-mapped values:
  // tone curve, then an edge-preserving denoise (blend weight in [0, 1]
  // towards a 5x5 bilateral filter), then an unsharp mask of this gain.
  enum class Tone { Srgb, Filmic };
  Tone tone = Tone::Srgb;
  double denoise = 0, sharpen = 0;
  // Video encoding of a .mp4/.mkv output (write_clip): "" keeps the default
  // writer; "h264"/"h265" encode with ffmpeg's libx264/libx265 at this CRF,
  // yuv420p, as phones and action cameras write.
  std::string codec;
  int crf = 23;
};

// The camera tone curve: linear light [0,1] -> encoded [0,1]; monotone, 0 -> 0, 1 -> 1.
double tone_curve(double linear, SynthSpec::Tone tone);
// In-camera processing of encoded (3,H,W) values, in place: bilateral
// denoise blended with weight `denoise`, then unsharp mask with gain `sharpen`.
void camera_process(nn::Tensor& encoded, double denoise, double sharpen);

// Flow from the first image to the second, (2,H,W) px: what the warping
// interpolator needs (the synth command passes the project's RAFT).
using FlowFunction = std::function<nn::Tensor(const ss::RgbImage&, const ss::RgbImage&)>;

// The frame a fraction tau in (0, 1) of the way from a to b, by flow-based
// warping with the linear motion model of Jiang et al. (Super SloMo, CVPR
// 2018): the flows from the new frame back to a and on to b are
//   F_t0 = -(1 - tau) tau F_ab + tau^2 F_ba,  F_t1 = (1 - tau)^2 F_ab - tau (1 - tau) F_ba,
// and the frame is (1 - tau) a(x + F_t0) + tau b(x + F_t1), bilinear, on the
// 8-bit values. Each frame's blur moves with its pixels, so the blur stays
// while the motion per output frame shrinks by tau.
ss::RgbImage warp_interpolate(const ss::RgbImage& a, const ss::RgbImage& b, const nn::Tensor& flow_ab,
                                  const nn::Tensor& flow_ba, double tau);

// Source image in linear light, (3, H, W), floats in [0, 1].
nn::Tensor srgb_to_linear(const ss::RgbImage& img);
// A seeded procedural texture (value noise + sharp-edged shapes) for when no
// photo is given.
ss::RgbImage procedural_texture(int width, int height, uint64_t seed);

double srgb_encode(double linear);  // [0,1] -> [0,1]
double srgb_decode(double encoded);

// Bilinear sample of a (C,H,W) image at (x, y), coordinates clamped to the
// image so the border is repeated; out gets C values.
void sample_clamped(const nn::Tensor& img, double x, double y, float* out);
// The same with the image mirrored beyond its edges (SynthSpec::mirror_photo).
void sample_mirrored(const nn::Tensor& img, double x, double y, float* out);

class SynthRenderer {
 public:
  SynthRenderer(const SynthSpec& spec, const ss::RgbImage& source);

  // Output px of a background content point at time t (frames), given the
  // point's output position at t = 0 (the inverse of the camera model's mapping).
  void background_position(double x0, double y0, double t, double* x, double* y) const;
  // The sharp scene at time t, linear light (3,H,W).
  nn::Tensor render_sharp(double t) const;
  // Rendered frame opening at t (frame units), exposure alpha: linear (3,H,W).
  nn::Tensor render_exposure_linear(double t) const;
  // Number of sub-frames render_exposure_linear uses.
  int subframes() const { return subframes_; }
  double max_speed() const { return max_speed_; }
  // Noise, sRGB, 8 bit.
  ss::RgbImage finish(const nn::Tensor& linear, uint64_t frame_seed) const;

  // The output clip (tampering applied), and the ground truth describing it:
  // per output frame its kind and nominal opening time, and
  // "tampered_segments", the runs of output pairs (F_i, F_i+1) that are not
  // two consecutive rendered frames: deletion (factor k), interpolation
  // (factor, method) or duplicate. `flow` is needed for Interp::Warp.
  std::vector<ss::RgbImage> render_clip(nlohmann::json* truth, const FlowFunction& flow = {}) const;

  const SynthSpec& spec() const { return spec_; }
  // Output px at t1 of the background content seen at output px (x0, y0) at t0.
  void move_content(double x0, double y0, double t0, double t1, double* x, double* y) const;
  // The camera's content translation at time t: pan (with accel) plus shake.
  void camera_shift(double t, double* dx, double* dy) const;
  // Rolling shutter: time offset of row y's exposure (frames).
  double row_delay(double y) const { return spec_.rolling_shutter * y / spec_.height; }
  // Mean over a grid of background points of the path length their content
  // travels during the exposure opening at t (px, the true blur length along
  // the curved motion, rolling shutter included), and of the straight
  // displacement from t to t + dt (px).
  double mean_blur_path(double t) const;
  double mean_displacement(double t, double dt) const;

  // Ground-truth motion of whatever is visible at each output pixel at time t
  // (the topmost object, else the background) from t to t + dt: (2,H,W) px.
  // dt = 1 frame of the rendered clip gives the true flow to the next frame,
  // dt = alpha the true blur vector of the frame opening at t.
  nn::Tensor true_motion(double t, double dt) const;

 private:
  // The scene at time t; output pixel (x, y) shows scene point
  // (x + shift_x, y + shift_y) (SynthSpec::stabilise's translation).
  void scene_at(double t, nn::Tensor& out, double shift_x = 0, double shift_y = 0) const;
  // SynthSpec::stabilise's translation of the frame opening at t (0 without).
  void stabiliser_shift(double t, double* sx, double* sy) const;
  SynthSpec spec_;
  nn::Tensor src_;  // (3,Hs,Ws) linear
  double base_scale_ = 1;  // output px per source px at t = 0
  double max_speed_ = 0;   // px / frame, the largest in the clip
  int subframes_ = 1;
  struct Wave {
    double amp, freq, phase;  // px, cycles per frame, rad
  };
  std::vector<Wave> shake_x_, shake_y_;
  void draw_shake();  // fills shake_x_, shake_y_ from the seed
};

// The spec a ground-truth JSON describes (motion, timing, objects; not the
// photo). Throws Error(BadInput) when fields are missing.
SynthSpec spec_from_truth(const nlohmann::json& truth);

// Writes the clip: a folder (PNG frames frame_00000.png... and
// ground_truth.json inside) when `out` has no video extension, else a video
// (.avi/.mkv: lossless FFV1; .mp4: mp4v; with codec "h264"/"h265" an
// ffmpeg libx264/libx265 encode at `crf`, yuv420p, into .mp4/.mkv) with
// ground truth at <out minus extension>.json. Folder output goes to a temporary sibling first and is
// renamed into place, so a failure leaves nothing behind.
void write_clip(const std::vector<ss::RgbImage>& frames, const nlohmann::json& truth, double fps,
                const std::string& out, const std::string& codec = "", int crf = 23);

}  // namespace ss::est
