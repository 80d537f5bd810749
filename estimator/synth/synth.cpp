#include "estimator/synth/synth.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <random>
#include <sys/wait.h>

#include <cerrno>

#include "core/error.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/io.h"
#include "estimator/input/media.h"

namespace ss::est {

namespace fs = std::filesystem;

double srgb_decode(double e) { return e <= 0.04045 ? e / 12.92 : std::pow((e + 0.055) / 1.055, 2.4); }
double srgb_encode(double l) {
  l = std::clamp(l, 0.0, 1.0);
  return l <= 0.0031308 ? 12.92 * l : 1.055 * std::pow(l, 1 / 2.4) - 0.055;
}

double tone_curve(double linear, SynthSpec::Tone tone) {
  const double u = srgb_encode(linear);
  if (tone == SynthSpec::Tone::Srgb) return u;
  // Filmic: an S-curve on the sRGB values (more mid-tone contrast, soft toe
  // and shoulder, as phone pipelines render). Slope >= 0.5 everywhere, so
  // it stays monotone and keeps 0 and 1.
  return 0.5 * u + 0.5 * u * u * (3 - 2 * u);
}

namespace {

// 5x5 bilateral filter of one channel (spatial sigma 1.5 px, range sigma 0.08
// in encoded units: about 20 of 255), edges clamped.
void bilateral_channel(const float* in, float* out, int W, int H) {
  float ws[5][5];
  for (int dy = -2; dy <= 2; ++dy)
    for (int dx = -2; dx <= 2; ++dx) ws[dy + 2][dx + 2] = float(std::exp(-(dx * dx + dy * dy) / (2 * 1.5 * 1.5)));
  constexpr int kBins = 1024;  // range weight of |difference| in [0, 1]
  static const std::vector<float> wr = [] {
    std::vector<float> w(kBins + 1);
    for (int i = 0; i <= kBins; ++i) w[i] = float(std::exp(-std::pow(double(i) / kBins / 0.08, 2) / 2));
    return w;
  }();
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const float c = in[size_t(y) * W + x];
      float sum = 0, norm = 0;
      for (int dy = -2; dy <= 2; ++dy) {
        const int yy = std::clamp(y + dy, 0, H - 1);
        for (int dx = -2; dx <= 2; ++dx) {
          const float v = in[size_t(yy) * W + std::clamp(x + dx, 0, W - 1)];
          const int bin = std::min(kBins, int(std::abs(v - c) * kBins));
          const float w = ws[dy + 2][dx + 2] * wr[bin];
          sum += w * v;
          norm += w;
        }
      }
      out[size_t(y) * W + x] = sum / norm;
    }
}

// 3x3 binomial blur ([1 2 1]/4 both ways) of one channel, edges clamped.
void binomial_channel(const float* in, float* out, int W, int H) {
  std::vector<float> tmp(size_t(W) * H);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const float* r = in + size_t(y) * W;
      tmp[size_t(y) * W + x] = 0.25f * r[std::max(x - 1, 0)] + 0.5f * r[x] + 0.25f * r[std::min(x + 1, W - 1)];
    }
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      out[size_t(y) * W + x] = 0.25f * tmp[size_t(std::max(y - 1, 0)) * W + x] + 0.5f * tmp[size_t(y) * W + x] +
                               0.25f * tmp[size_t(std::min(y + 1, H - 1)) * W + x];
}

}  // namespace

void camera_process(nn::Tensor& enc, double denoise, double sharpen) {
  const int W = enc.w(), H = enc.h();
  std::vector<float> f(size_t(W) * H);
  for (int c = 0; c < enc.c(); ++c) {
    float* p = enc.channel(c);
    if (denoise > 0) {
      bilateral_channel(p, f.data(), W, H);
      for (size_t i = 0; i < f.size(); ++i) p[i] = float((1 - denoise) * p[i] + denoise * f[i]);
    }
    if (sharpen > 0) {
      binomial_channel(p, f.data(), W, H);
      for (size_t i = 0; i < f.size(); ++i) p[i] = float(p[i] + sharpen * (p[i] - f[i]));
    }
  }
}

nn::Tensor srgb_to_linear(const ss::RgbImage& img) {
  nn::Tensor t = nn::Tensor::zeros({3, img.height, img.width});  // (3,H,W)
  float lut[256];
  for (int i = 0; i < 256; ++i) lut[i] = float(srgb_decode(i / 255.0));
  const size_t n = size_t(img.width) * img.height;
  for (size_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) t.channel(c)[i] = lut[img.rgb[3 * i + c]];
  return t;
}

void sample_clamped(const nn::Tensor& img, double x, double y, float* out) {
  const int H = img.h(), W = img.w();
  x = std::clamp(x, 0.0, double(W - 1));
  y = std::clamp(y, 0.0, double(H - 1));
  const int x0 = std::min(int(x), W - 2 < 0 ? 0 : W - 2), y0 = std::min(int(y), H - 2 < 0 ? 0 : H - 2);
  const int x1 = std::min(x0 + 1, W - 1), y1 = std::min(y0 + 1, H - 1);
  const float fx = float(x - x0), fy = float(y - y0);
  for (int c = 0; c < img.c(); ++c) {
    const float* p = img.channel(c);
    const float a = p[size_t(y0) * W + x0], b = p[size_t(y0) * W + x1];
    const float d = p[size_t(y1) * W + x0], e = p[size_t(y1) * W + x1];
    out[c] = (a * (1 - fx) + b * fx) * (1 - fy) + (d * (1 - fx) + e * fx) * fy;
  }
}

void sample_mirrored(const nn::Tensor& img, double x, double y, float* out) {
  // Reflect into [0, n - 1] with period 2 (n - 1): the image continues as its mirror image.
  auto reflect = [](double v, int n) {
    if (n < 2) return 0.0;
    const double period = 2.0 * (n - 1);
    v = std::fmod(std::abs(v), period);
    return v > n - 1 ? period - v : v;
  };
  sample_clamped(img, reflect(x, img.w()), reflect(y, img.h()), out);
}

ss::RgbImage procedural_texture(int width, int height, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0, 1);
  std::vector<double> img(size_t(width) * height * 3, 0.0);
  // Value noise over four octaves: texture at every scale for the flow.
  for (int cell : {96, 40, 16, 6}) {
    const int gw = width / cell + 2, gh = height / cell + 2;
    std::vector<double> g(size_t(gw) * gh * 3);
    for (auto& v : g) v = U(rng);
    const double amp = cell / 160.0;
    for (int y = 0; y < height; ++y)
      for (int x = 0; x < width; ++x) {
        const double gx = double(x) / cell, gy = double(y) / cell;
        const int ix = int(gx), iy = int(gy);
        const double fx = gx - ix, fy = gy - iy;
        for (int c = 0; c < 3; ++c) {
          auto G = [&](int a, int b) { return g[(size_t(b) * gw + a) * 3 + c]; };
          const double v = (G(ix, iy) * (1 - fx) + G(ix + 1, iy) * fx) * (1 - fy) +
                           (G(ix, iy + 1) * (1 - fx) + G(ix + 1, iy + 1) * fx) * fy;
          img[(size_t(y) * width + x) * 3 + c] += amp * v;
        }
      }
  }
  // Sharp-edged shapes: the blur classifier needs edges to see blur.
  const int shapes = std::max(8, width * height / 4000);
  for (int s = 0; s < shapes; ++s) {
    const double cx = U(rng) * width, cy = U(rng) * height, r = 4 + U(rng) * 30;
    const double col[3] = {U(rng), U(rng), U(rng)};
    const bool disc = U(rng) < 0.5;
    for (int y = std::max(0, int(cy - r)); y < std::min(height, int(cy + r) + 1); ++y)
      for (int x = std::max(0, int(cx - r)); x < std::min(width, int(cx + r) + 1); ++x) {
        const bool in = disc ? std::hypot(x - cx, y - cy) < r : true;
        if (!in) continue;
        for (int c = 0; c < 3; ++c) img[(size_t(y) * width + x) * 3 + c] = col[c];
      }
  }
  double lo = 1e9, hi = -1e9;
  for (double v : img) lo = std::min(lo, v), hi = std::max(hi, v);
  ss::RgbImage out;
  out.width = width;
  out.height = height;
  out.rgb.resize(img.size());
  for (size_t i = 0; i < img.size(); ++i)
    out.rgb[i] = uint8_t(std::lround(10 + 235 * (img[i] - lo) / std::max(1e-9, hi - lo)));
  return out;
}

SynthRenderer::SynthRenderer(const SynthSpec& spec, const ss::RgbImage& source) : spec_(spec) {
  if (spec.width < 8 || spec.height < 8 || spec.width > 8192 || spec.height > 8192)
    throw Error(ErrorKind::Usage, "synth: resolution must be between 8x8 and 8192x8192");
  if (spec.frames < 1 || spec.frames > 100000) throw Error(ErrorKind::Usage, "synth: need 1 to 100000 frames");
  if (!(spec.fps > 0)) throw Error(ErrorKind::Usage, "synth: fps must be > 0");
  if (!(spec.alpha >= 0 && spec.alpha <= 1)) throw Error(ErrorKind::Usage, "synth: alpha must be in [0, 1]");
  if (spec.drop < 1 || spec.duplicate < 0 || spec.insert_blended < 0)
    throw Error(ErrorKind::Usage, "synth: need --drop >= 1, --duplicate >= 0, --insert-blended >= 0");
  if (source.width < 2 || source.height < 2) throw Error(ErrorKind::BadInput, "synth: source image too small");
  src_ = srgb_to_linear(source);
  // Sharpest view of the photo that still covers the frame (with margin for
  // the zoom/rotation corners); never below the photo's own resolution.
  base_scale_ = std::max({1.0, 1.1 * spec.width / source.width, 1.1 * spec.height / source.height});
  if (spec.delete_factor < 1 || (spec.delete_factor > 1 && !(0 <= spec.delete_from && spec.delete_from < spec.delete_to)))
    throw Error(ErrorKind::Usage, "synth: need --delete-factor >= 1 and 0 <= --delete-from < --delete-to");
  if (spec.interp_factor < 1 || spec.interp_factor > 16 ||
      (spec.interp_factor > 1 && !(0 <= spec.interp_from && spec.interp_from < spec.interp_to)))
    throw Error(ErrorKind::Usage, "synth: need 1 <= --interpolate <= 16 and 0 <= --interpolate-from < --interpolate-to");
  if (spec.duplicate_from < 0 || spec.duplicate_to < 0)
    throw Error(ErrorKind::Usage, "synth: --duplicate-from and --duplicate-to must be >= 0");
  if (!(spec.shake >= 0) || !(spec.rolling_shutter >= 0 && spec.rolling_shutter <= 1) ||
      !(spec.denoise >= 0 && spec.denoise <= 1) || !(spec.sharpen >= 0 && spec.sharpen <= 10))
    throw Error(ErrorKind::Usage, "synth: need --shake >= 0, --rolling-shutter, --denoise in [0, 1], --sharpen in [0, 10]");
  if (!spec.codec.empty() && spec.codec != "h264" && spec.codec != "h265")
    throw Error(ErrorKind::Usage, "synth: --codec must be h264 or h265");
  if (spec.crf < 0 || spec.crf > 51) throw Error(ErrorKind::Usage, "synth: --crf must be 0 to 51");
  draw_shake();
  double shake_speed[2] = {0, 0};
  for (int a = 0; a < 2; ++a)
    for (const auto& w : a ? shake_y_ : shake_x_) shake_speed[a] += 2 * M_PI * w.freq * w.amp;
  const double T = spec.time_of(spec.frames) + 1 + spec.rolling_shutter;
  const double r = 0.5 * std::hypot(spec.width, spec.height);
  const double rot = std::abs(spec.rotation_deg) * M_PI / 180;
  for (double t : {0.0, T}) {
    const double m = std::exp(spec.zoom * t);
    const double v = std::hypot(spec.pan_x, spec.pan_y) * std::abs(1 + spec.accel * t) +
                     std::hypot(shake_speed[0], shake_speed[1]);
    max_speed_ = std::max(max_speed_, v + (std::abs(spec.zoom) + rot) * m * r);
    for (const auto& o : spec.objects)
      max_speed_ = std::max(max_speed_, std::hypot(o.vx + o.ax * t, o.vy + o.ay * t));
  }
  subframes_ = int(std::floor(2 * spec.alpha * max_speed_)) + 1;
}

void SynthRenderer::draw_shake() {
  if (spec_.shake <= 0) return;
  // Three waves per axis; amplitudes sum to `shake`; 1-8 Hz at the clip's
  // rendered frame rate, so a 120 fps clip shakes less per frame than 24 fps.
  std::mt19937_64 rng(spec_.seed * 2654435761ULL + 17);
  std::uniform_real_distribution<double> U(0, 1);
  for (auto* axis : {&shake_x_, &shake_y_}) {
    double wsum = 0;
    for (int k = 0; k < 3; ++k) {
      axis->push_back({0.2 + U(rng), (1 + 7 * U(rng)) / spec_.fps, 2 * M_PI * U(rng)});
      wsum += axis->back().amp;
    }
    for (auto& w : *axis) w.amp *= spec_.shake / wsum;
  }
}

void SynthRenderer::camera_shift(double t, double* dx, double* dy) const {
  const double s = t + 0.5 * spec_.accel * t * t;
  *dx = spec_.pan_x * s;
  *dy = spec_.pan_y * s;
  // Shake is 0 at t = 0, so frame 0 sees the same view with or without it.
  for (const auto& w : shake_x_) *dx += w.amp * (std::sin(2 * M_PI * w.freq * t + w.phase) - std::sin(w.phase));
  for (const auto& w : shake_y_) *dy += w.amp * (std::sin(2 * M_PI * w.freq * t + w.phase) - std::sin(w.phase));
}

void SynthRenderer::background_position(double x0, double y0, double t, double* x, double* y) const {
  move_content(x0, y0, 0, t, x, y);
}

void SynthRenderer::move_content(double x0, double y0, double t0, double t1, double* x, double* y) const {
  const double cx = 0.5 * (spec_.width - 1), cy = 0.5 * (spec_.height - 1);
  double d0x, d0y, d1x, d1y;
  camera_shift(t0, &d0x, &d0y);
  camera_shift(t1, &d1x, &d1y);
  // Back to the camera-frame coordinate u at t0, then forward to t1.
  const double m0 = std::exp(spec_.zoom * t0), th0 = spec_.rotation_deg * M_PI / 180 * t0;
  const double m1 = std::exp(spec_.zoom * t1), th1 = spec_.rotation_deg * M_PI / 180 * t1;
  const double px = x0 - cx - d0x, py = y0 - cy - d0y;
  const double ux = (std::cos(th0) * px + std::sin(th0) * py) / m0;
  const double uy = (-std::sin(th0) * px + std::cos(th0) * py) / m0;
  *x = cx + d1x + m1 * (std::cos(th1) * ux - std::sin(th1) * uy);
  *y = cy + d1y + m1 * (std::sin(th1) * ux + std::cos(th1) * uy);
}

namespace {
// The background points the truth's mean blur and motion average over: an 8x6 grid.
template <typename F>
double grid_mean(int W, int H, F f) {
  double sum = 0;
  for (int j = 0; j < 6; ++j)
    for (int i = 0; i < 8; ++i) sum += f(W * (i + 0.5) / 8, H * (j + 0.5) / 6);
  return sum / 48;
}
}  // namespace

double SynthRenderer::mean_blur_path(double t) const {
  constexpr int kSteps = 64;
  return grid_mean(spec_.width, spec_.height, [&](double x, double y) {
    const double t0 = t + row_delay(y);
    double len = 0, px = x, py = y;
    for (int k = 1; k <= kSteps; ++k) {
      double qx, qy;
      move_content(x, y, t0, t0 + spec_.alpha * k / kSteps, &qx, &qy);
      len += std::hypot(qx - px, qy - py);
      px = qx, py = qy;
    }
    return len;
  });
}

double SynthRenderer::mean_displacement(double t, double dt) const {
  double s0x, s0y, s1x, s1y;
  stabiliser_shift(t, &s0x, &s0y);
  stabiliser_shift(t + dt, &s1x, &s1y);
  return grid_mean(spec_.width, spec_.height, [&](double x, double y) {
    const double t0 = t + row_delay(y);
    double qx, qy;
    move_content(x, y, t0, t0 + dt, &qx, &qy);
    return std::hypot(qx - x - (s1x - s0x), qy - y - (s1y - s0y));
  });
}

void SynthRenderer::stabiliser_shift(double t, double* sx, double* sy) const {
  *sx = *sy = 0;
  if (!spec_.stabilise) return;
  camera_shift(t + 0.5 * spec_.alpha, sx, sy);  // mid-exposure
}

void SynthRenderer::scene_at(double t, nn::Tensor& out, double shift_x, double shift_y) const {
  const int W = spec_.width, H = spec_.height;
  const double cx = 0.5 * (W - 1), cy = 0.5 * (H - 1);
  const double scx = 0.5 * (src_.w() - 1), scy = 0.5 * (src_.h() - 1);
  const auto sample_background = spec_.mirror_photo ? sample_mirrored : sample_clamped;
  struct Obj {
    double x, y, r, tx, ty;
  };
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y) {
    // Rolling shutter: each row sees the scene at its own time.
    const double tt = t + row_delay(y);
    const double m = std::exp(spec_.zoom * tt), th = spec_.rotation_deg * M_PI / 180 * tt;
    double dx, dy;
    camera_shift(tt, &dx, &dy);
    const double k = 1.0 / (base_scale_ * m), ct = std::cos(th), st = std::sin(th);
    std::vector<Obj> objs;
    for (const auto& o : spec_.objects)
      objs.push_back({o.x0 + o.vx * tt + 0.5 * o.ax * tt * tt, o.y0 + o.vy * tt + 0.5 * o.ay * tt * tt, o.radius,
                      o.tex_x, o.tex_y});
    float px[3], ob[3];
    for (int x = 0; x < W; ++x) {
      // Inverse camera: output pixel -> source point.
      const double X = x + shift_x, Y = y + shift_y;
      const double ux = X - cx - dx, uy = Y - cy - dy;
      sample_background(src_, scx + k * (ct * ux + st * uy), scy + k * (-st * ux + ct * uy), px);
      for (const Obj& o : objs) {
        const double d = std::hypot(X - o.x, Y - o.y);
        // One pixel of anti-aliased edge keeps the object's boundary motion smooth.
        const double cover = std::clamp(o.r - d + 0.5, 0.0, 1.0);
        if (cover <= 0) continue;
        sample_clamped(src_, o.tx + (X - o.x) / base_scale_, o.ty + (Y - o.y) / base_scale_, ob);
        for (int c = 0; c < 3; ++c) px[c] = float(px[c] * (1 - cover) + ob[c] * cover);
      }
      for (int c = 0; c < 3; ++c) out.at(c, y, x) = px[c];
    }
  }
}

nn::Tensor SynthRenderer::true_motion(double t, double dt) const {
  const int W = spec_.width, H = spec_.height;
  nn::Tensor out = nn::Tensor::zeros({2, H, W});  // (2,H,W)
  auto obj_pos = [&](const SynthObject& o, double tt, double* x, double* y) {
    *x = o.x0 + o.vx * tt + 0.5 * o.ax * tt * tt;
    *y = o.y0 + o.vy * tt + 0.5 * o.ay * tt * tt;
  };
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const double t0 = t + row_delay(y);  // rolling shutter: the row's own time
      double X, Y;
      move_content(x, y, t0, t0 + dt, &X, &Y);
      // The last object drawn over this pixel (more than half covering) owns it.
      for (const auto& o : spec_.objects) {
        double ox, oy;
        obj_pos(o, t0, &ox, &oy);
        if (o.radius - std::hypot(x - ox, y - oy) + 0.5 <= 0.5) continue;
        double ox1, oy1;
        obj_pos(o, t0 + dt, &ox1, &oy1);
        X = x + ox1 - ox;
        Y = y + oy1 - oy;
      }
      out.at(0, y, x) = float(X - x);
      out.at(1, y, x) = float(Y - y);
    }
  return out;
}

SynthSpec spec_from_truth(const nlohmann::json& j) {
  SynthSpec s;
  try {
    s.width = j.at("width");
    s.height = j.at("height");
    s.alpha = j.at("alpha_rendered");
    s.fps = j.at("fps_rendered");
    const auto& c = j.at("camera");
    s.pan_x = c.at("pan_x");
    s.pan_y = c.at("pan_y");
    s.accel = c.at("accel");
    s.zoom = c.at("zoom");
    s.rotation_deg = c.at("rotation_deg");
    for (const auto& o : j.at("objects")) {
      SynthObject b;
      b.x0 = o.at("x0");
      b.y0 = o.at("y0");
      b.vx = o.at("vx");
      b.vy = o.at("vy");
      b.ax = o.at("ax");
      b.ay = o.at("ay");
      b.radius = o.at("radius");
      s.objects.push_back(b);
    }
    const auto& t = j.at("tampering");
    s.drop = t.at("drop");
    s.stabilise = j.value("stabilised", false);
    s.duplicate = t.at("duplicate");
    s.insert_blended = t.at("insert_blended");
    s.duplicate_from = t.value("duplicate_from", 0);
    s.duplicate_to = t.value("duplicate_to", 0);
    s.interp_factor = t.value("interpolate", 1);
    s.interp_from = t.value("interpolate_from", 0);
    s.interp_to = t.value("interpolate_to", 0);
    s.interp_method = t.value("interpolate_method", std::string("blend")) == "warp" ? SynthSpec::Interp::Warp
                                                                                      : SynthSpec::Interp::Blend;
    s.mirror_photo = j.value("mirror_photo", false);
    s.delete_factor = t.value("delete_factor", 1);
    s.delete_from = t.value("delete_from", 0);
    s.delete_to = t.value("delete_to", 0);
    s.frames = int(j.at("frames").size());
    s.seed = j.value("seed", uint64_t(1));
    s.shake = c.value("shake_px", 0.0);
    s.rolling_shutter = j.value("rolling_shutter", 0.0);
  } catch (const nlohmann::json::exception& e) {
    throw Error(ErrorKind::BadInput, std::string("ground truth lacks a field: ") + e.what());
  }
  return s;
}

nn::Tensor SynthRenderer::render_sharp(double t) const {
  nn::Tensor out = nn::Tensor::zeros({3, spec_.height, spec_.width});  // (3,H,W)
  scene_at(t, out);
  return out;
}

nn::Tensor SynthRenderer::render_exposure_linear(double t) const {
  nn::Tensor acc = nn::Tensor::zeros({3, spec_.height, spec_.width});  // (3,H,W)
  nn::Tensor sub = nn::Tensor::zeros({3, spec_.height, spec_.width});  // (3,H,W)
  const int n = subframes_;
  double sx, sy;
  stabiliser_shift(t, &sx, &sy);
  for (int j = 0; j < n; ++j) {
    scene_at(t + spec_.alpha * (j + 0.5) / n, sub, sx, sy);
    const size_t N = acc.numel();
    float* a = acc.data();
    const float* b = sub.data();
    for (size_t i = 0; i < N; ++i) a[i] += b[i];
  }
  const float inv = 1.0f / float(n);
  for (size_t i = 0; i < acc.numel(); ++i) acc.data()[i] *= inv;
  return acc;
}

ss::RgbImage SynthRenderer::finish(const nn::Tensor& lin, uint64_t frame_seed) const {
  const int W = lin.w(), H = lin.h();
  ss::RgbImage out;
  out.width = W;
  out.height = H;
  out.rgb.resize(size_t(W) * H * 3);
  std::mt19937_64 rng(frame_seed);
  std::normal_distribution<double> N01(0, 1);
  // Tone-mapped values go straight to 8 bits unless the camera processes them
  // (then through enc, (3,H,W)): without processing the frames stay bit-identical
  // to those the double-precision path always gave.
  const bool process = spec_.denoise > 0 || spec_.sharpen > 0;
  nn::Tensor enc = process ? nn::Tensor::zeros({3, H, W}) : nn::Tensor();
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      for (int c = 0; c < 3; ++c) {
        double v = lin.at(c, y, x);
        if (spec_.noise) {
          // Poisson shot noise on the electron count (exact below 50 e-, its
          // Gaussian limit above), plus Gaussian read noise.
          const double e = std::max(0.0, v) * spec_.full_well;
          double shot;
          if (e < 50) {
            std::poisson_distribution<int> P(e);
            shot = P(rng);
          } else {
            shot = e + std::sqrt(e) * N01(rng);
          }
          v = (shot + spec_.read_noise * N01(rng)) / spec_.full_well;
        }
        const double u = tone_curve(v, spec_.tone);
        if (process)
          enc.at(c, y, x) = float(u);
        else
          out.rgb[(size_t(y) * W + x) * 3 + c] = uint8_t(std::lround(255 * u));
      }
  if (!process) return out;
  camera_process(enc, spec_.denoise, spec_.sharpen);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      for (int c = 0; c < 3; ++c)
        out.rgb[(size_t(y) * W + x) * 3 + c] = uint8_t(std::lround(255 * std::clamp(double(enc.at(c, y, x)), 0.0, 1.0)));
  return out;
}

double SynthSpec::time_of(int k) const {
  double t = double(k);
  if (delete_factor > 1) t += double(delete_factor - 1) * (std::clamp(k, delete_from, delete_to) - delete_from);
  return t * drop;
}

namespace {

// Runs of output pairs (F_i, F_i+1) that are not two consecutive rendered
// frames, from the frames' kinds and nominal times: a duplicate repeats its
// predecessor; a pair touching a blend or warp frame is interpolation by
// (rendered interval / its interval); two rendered frames further apart than
// one rendered interval (`step`, the --drop factor) are deletion by that ratio.
nlohmann::json tampered_segments(const nlohmann::json& frames, int step) {
  using nlohmann::json;
  json segs = json::array();
  for (size_t i = 0; i + 1 < frames.size(); ++i) {
    const std::string a = frames[i].at("kind"), b = frames[i + 1].at("kind");
    const double dt = double(frames[i + 1].at("t_open")) - double(frames[i].at("t_open"));
    json seg;
    if (b == "duplicate") {
      seg = {{"kind", "duplicate"}, {"factor", 1}};
    } else if (a == "blend" || a == "warp" || b == "blend" || b == "warp") {
      const std::string method = (a == "rendered" || a == "duplicate") ? b : a;
      seg = {{"kind", "interpolation"}, {"factor", int(std::lround(step / dt))}, {"method", method}};
    } else if (std::abs(dt - step) > 1e-9) {
      seg = {{"kind", "deletion"}, {"factor", int(std::lround(dt / step))}};
    } else {
      continue;
    }
    if (!segs.empty()) {
      json& prev = segs.back();
      const bool same = prev.at("kind") == seg.at("kind") && prev.at("factor") == seg.at("factor") &&
                        prev.value("method", "") == seg.value("method", "");
      if (same && size_t(prev.at("last")) + 1 == i) {
        prev["last"] = i;
        continue;
      }
    }
    seg["first"] = i;
    seg["last"] = i;
    segs.push_back(seg);
  }
  return segs;
}

}  // namespace

ss::RgbImage warp_interpolate(const ss::RgbImage& a, const ss::RgbImage& b, const nn::Tensor& flow_ab,
                                  const nn::Tensor& flow_ba, double tau) {
  const int W = a.width, H = a.height;
  if (b.width != W || b.height != H || flow_ab.c() != 2 || flow_ab.h() != H || flow_ab.w() != W ||
      flow_ba.c() != 2 || flow_ba.h() != H || flow_ba.w() != W)
    throw Error(ErrorKind::Internal, "warp_interpolate: frames and flows differ in size");
  auto planar = [](const ss::RgbImage& img) {
    nn::Tensor t = nn::Tensor::zeros({3, img.height, img.width});  // (3,H,W), 8-bit values
    const size_t n = size_t(img.width) * img.height;
    for (size_t i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) t.channel(c)[i] = img.rgb[3 * i + c];
    return t;
  };
  const nn::Tensor A = planar(a), B = planar(b);  // (3,H,W)
  ss::RgbImage out;
  out.width = W;
  out.height = H;
  out.rgb.resize(size_t(W) * H * 3);
  const double c_ab0 = -(1 - tau) * tau, c_ba0 = tau * tau;
  const double c_ab1 = (1 - tau) * (1 - tau), c_ba1 = -tau * (1 - tau);
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y) {
    float pa[3], pb[3];
    for (int x = 0; x < W; ++x) {
      const double fabx = flow_ab.at(0, y, x), faby = flow_ab.at(1, y, x);
      const double fbax = flow_ba.at(0, y, x), fbay = flow_ba.at(1, y, x);
      sample_clamped(A, x + c_ab0 * fabx + c_ba0 * fbax, y + c_ab0 * faby + c_ba0 * fbay, pa);
      sample_clamped(B, x + c_ab1 * fabx + c_ba1 * fbax, y + c_ab1 * faby + c_ba1 * fbay, pb);
      for (int c = 0; c < 3; ++c)
        out.rgb[(size_t(y) * W + x) * 3 + c] =
            uint8_t(std::clamp(std::lround((1 - tau) * pa[c] + tau * pb[c]), 0L, 255L));
    }
  }
  return out;
}

std::vector<ss::RgbImage> SynthRenderer::render_clip(nlohmann::json* truth, const FlowFunction& flow) const {
  using nlohmann::json;
  const bool warp = spec_.interp_factor > 1 && spec_.interp_method == SynthSpec::Interp::Warp;
  if (warp && !flow) throw Error(ErrorKind::Usage, "synth: warping interpolation needs a flow model");
  std::vector<ss::RgbImage> out;
  json frames = json::array();
  const double cx = 0.5 * (spec_.width - 1), cy = 0.5 * (spec_.height - 1);
  auto describe = [&](double t, double dt) {  // dt: rendered time to the next output frame
    json f;
    f["t_open"] = t;
    f["t_close"] = t + spec_.alpha;
    double pdx, pdy;
    camera_shift(t, &pdx, &pdy);
    f["pan_dx"] = pdx;  // shake included
    f["pan_dy"] = pdy;
    // Mean over the frame of the true blur path (px, along the curved motion)
    // and of the motion to the next output frame (px), background only.
    f["blur_path_px"] = mean_blur_path(t);
    f["motion_px"] = mean_displacement(t, dt);
    f["zoom_scale"] = std::exp(spec_.zoom * t);
    f["rotation_deg"] = spec_.rotation_deg * t;
    json objs = json::array();
    for (const auto& o : spec_.objects)
      objs.push_back({{"x", o.x0 + o.vx * t + 0.5 * o.ax * t * t}, {"y", o.y0 + o.vy * t + 0.5 * o.ay * t * t}});
    f["objects"] = objs;
    double x1, y1;
    background_position(cx, cy, t + dt, &x1, &y1);
    double x0, y0;
    background_position(cx, cy, t, &x0, &y0);
    // Motion of the frame centre's content to the next rendered frame (in
    // the output frames: after the stabiliser's translation).
    double s0x, s0y, s1x, s1y;
    stabiliser_shift(t, &s0x, &s0y);
    stabiliser_shift(t + dt, &s1x, &s1y);
    f["center_motion_px"] = {x1 - x0 - (s1x - s0x), y1 - y0 - (s1y - s0y)};
    return f;
  };
  auto rendered = [&](int k) {
    return finish(render_exposure_linear(spec_.time_of(k)), spec_.seed * 1000003ULL + uint64_t(k));
  };
  auto emit = [&](const ss::RgbImage& img, json f, const char* kind) {
    f["kind"] = kind;
    f["index"] = out.size();
    out.push_back(img);
    frames.push_back(std::move(f));
  };
  const bool dup_segment = spec_.duplicate_to > spec_.duplicate_from;
  ss::RgbImage cur = rendered(0);
  for (int k = 0; k < spec_.frames; ++k) {
    const double t = spec_.time_of(k), dt = spec_.time_of(k + 1) - t;
    // Frame k + 1, rendered at most once whichever insertions need it.
    std::optional<ss::RgbImage> next;
    auto get_next = [&]() -> const ss::RgbImage& {
      if (!next) next = rendered(k + 1);
      return *next;
    };
    const json f = describe(t, dt);
    emit(cur, f, "rendered");
    if (spec_.duplicate > 0 && (k + 1) % spec_.duplicate == 0 &&
        (!dup_segment || (spec_.duplicate_from <= k && k < spec_.duplicate_to)))
      emit(cur, f, "duplicate");
    if (spec_.insert_blended > 0 && (k + 1) % spec_.insert_blended == 0 && k + 1 < spec_.frames) {
      // Blend of 8-bit frames k and k+1, as a frame-rate converter would do.
      const ss::RgbImage& nb = get_next();
      ss::RgbImage b = cur;
      for (size_t i = 0; i < b.rgb.size(); ++i) b.rgb[i] = uint8_t((int(cur.rgb[i]) + nb.rgb[i] + 1) / 2);
      json d = describe(t + 0.5 * dt, 0.5 * dt);
      d["blend_of_t"] = {t, t + dt};
      emit(b, d, "blend");
    }
    if (spec_.interp_factor > 1 && spec_.interp_from <= k && k < spec_.interp_to && k + 1 < spec_.frames) {
      const int m = spec_.interp_factor;
      const ss::RgbImage& nb = get_next();
      nn::Tensor f01, f10;
      if (warp) {
        f01 = flow(cur, nb);  // (2,H,W)
        f10 = flow(nb, cur);  // (2,H,W)
      }
      for (int j = 1; j < m; ++j) {
        const double tau = double(j) / m;
        ss::RgbImage img;
        if (warp) {
          img = warp_interpolate(cur, nb, f01, f10, tau);
        } else {
          img = cur;
          for (size_t i = 0; i < img.rgb.size(); ++i)
            img.rgb[i] = uint8_t(std::lround((1 - tau) * cur.rgb[i] + tau * nb.rgb[i]));
        }
        json d = describe(t + tau * dt, dt / m);
        d["interpolated_from_t"] = {t, t + dt};
        emit(img, d, warp ? "warp" : "blend");
      }
    }
    if (k + 1 < spec_.frames) cur = next ? std::move(*next) : rendered(k + 1);
  }
  if (truth) {
    json& j = *truth;
    j["generator"] = "shutterscope synth";
    const double alpha_out = spec_.alpha / spec_.drop, fps_out = spec_.fps / spec_.drop;
    j["alpha"] = alpha_out;
    j["fps"] = fps_out;
    j["shutter_angle_deg"] = 360 * alpha_out;
    j["exposure_s"] = spec_.alpha / spec_.fps;
    j["alpha_rendered"] = spec_.alpha;
    j["fps_rendered"] = spec_.fps;
    j["width"] = spec_.width;
    j["height"] = spec_.height;
    j["subframes"] = subframes_;
    j["max_speed_px_per_frame"] = max_speed_;
    j["seed"] = spec_.seed;
    j["camera"] = {{"pan_x", spec_.pan_x}, {"pan_y", spec_.pan_y}, {"accel", spec_.accel},
                   {"zoom", spec_.zoom},   {"rotation_deg", spec_.rotation_deg}, {"base_scale", base_scale_}};
    json objs = json::array();
    for (const auto& o : spec_.objects)
      objs.push_back({{"x0", o.x0}, {"y0", o.y0}, {"vx", o.vx}, {"vy", o.vy}, {"ax", o.ax}, {"ay", o.ay},
                      {"radius", o.radius}});
    j["objects"] = objs;
    j["noise"] = spec_.noise ? json{{"full_well_e", spec_.full_well}, {"read_noise_e", spec_.read_noise}} : json();
    j["tampering"] = {{"drop", spec_.drop},
                      {"duplicate", spec_.duplicate},
                      {"insert_blended", spec_.insert_blended},
                      {"duplicate_from", spec_.duplicate_from},
                      {"duplicate_to", spec_.duplicate_to},
                      {"delete_factor", spec_.delete_factor},
                      {"delete_from", spec_.delete_from},
                      {"delete_to", spec_.delete_to},
                      {"interpolate", spec_.interp_factor},
                      {"interpolate_from", spec_.interp_from},
                      {"interpolate_to", spec_.interp_to},
                      {"interpolate_method", warp ? "warp" : "blend"}};
    j["mirror_photo"] = spec_.mirror_photo;
    j["camera"]["shake_px"] = spec_.shake;
    j["rolling_shutter"] = spec_.rolling_shutter;
    j["processing"] = {{"tone", spec_.tone == SynthSpec::Tone::Filmic ? "filmic" : "srgb"},
                       {"denoise", spec_.denoise},
                       {"sharpen", spec_.sharpen}};
    j["encoding"] = spec_.codec.empty() ? json() : json{{"codec", spec_.codec}, {"crf", spec_.crf}, {"pix_fmt", "yuv420p"}};
    double blur = 0;
    for (const auto& f : frames) blur += double(f.at("blur_path_px"));
    j["blur_path_px_mean"] = blur / double(frames.size());
    j["tampered_segments"] = tampered_segments(frames, spec_.drop);
    j["stabilised"] = spec_.stabilise;
    j["frames"] = frames;
  }
  return out;
}

namespace {

// Encodes PNG frames in `dir` with ffmpeg (libx264/libx265, CRF, yuv420p)
// into `dest` as container `format`. The writer in media.h cannot set a CRF
// or pick H.265, so the ffmpeg tool does it; it is run directly (no shell).
void ffmpeg_encode(const std::string& dir, double fps, const std::string& codec, int crf, const std::string& format,
                   const std::string& dest) {
  char rate[32], q[16];
  std::snprintf(rate, sizeof rate, "%.6g", fps);
  std::snprintf(q, sizeof q, "%d", crf);
  const std::string pattern = dir + "/frame_%05d.png";
  std::vector<std::string> args = {"ffmpeg", "-nostdin", "-loglevel", "error", "-y", "-framerate", rate,
                                   "-i", pattern, "-c:v", codec == "h265" ? "libx265" : "libx264",
                                   "-crf", q, "-preset", "medium", "-pix_fmt", "yuv420p"};
  if (codec == "h265") args.insert(args.end(), {"-x265-params", "log-level=error", "-tag:v", "hvc1"});
  args.insert(args.end(), {"-f", format, dest});
  std::vector<char*> argv;
  for (auto& s : args) argv.push_back(s.data());
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw Error(ErrorKind::OutputFailed, "cannot start ffmpeg");
  if (pid == 0) {
    execvp("ffmpeg", argv.data());
    _exit(127);
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
    throw Error(ErrorKind::OutputFailed, "ffmpeg failed to encode " + codec + (WIFEXITED(status) && WEXITSTATUS(status) == 127 ? " (ffmpeg not found)" : ""));
}

void write_encoded(const std::vector<ss::RgbImage>& frames, const nlohmann::json& truth, double fps,
                   const std::string& out, const std::string& ext, const std::string& codec, int crf) {
  if (ext != ".mp4" && ext != ".mkv") throw Error(ErrorKind::Usage, "synth: --codec needs a .mp4 or .mkv output");
  char tmpl[] = "/tmp/ss-synth-XXXXXX";
  if (!mkdtemp(tmpl)) throw Error(ErrorKind::OutputFailed, "cannot create a temporary folder in /tmp");
  const std::string dir = tmpl;
  std::error_code ec;
  try {
    char name[32];
    for (size_t i = 0; i < frames.size(); ++i) {
      io::stop_if_interrupted();
      std::snprintf(name, sizeof name, "/frame_%05zu.png", i);
      if (!io::write_image_file(frames[i], dir + name)) throw Error(ErrorKind::OutputFailed, "cannot write " + dir + name);
    }
    io::OutputBatch outs;  // the clip and its truth: both or none
    io::write_atomically(out, [&](const std::string& tmp) {
      ffmpeg_encode(dir, fps, codec, crf, ext == ".mp4" ? "mp4" : "matroska", tmp);
    });
    io::write_json((fs::path(out).parent_path() / fs::path(out).stem()).string() + ".json", truth);
    outs.commit();
  } catch (...) {
    fs::remove_all(dir, ec);
    throw;
  }
  fs::remove_all(dir, ec);
}

}  // namespace

void write_clip(const std::vector<ss::RgbImage>& frames, const nlohmann::json& truth, double fps,
                const std::string& out, const std::string& codec, int crf) {
  if (frames.empty()) throw Error(ErrorKind::Internal, "write_clip: no frames");
  const std::string ext = io::lower_extension(out);
  if (!codec.empty()) return write_encoded(frames, truth, fps, out, ext, codec, crf);
  std::error_code ec;
  if (ext == ".avi" || ext == ".mkv" || ext == ".mp4") {
    // OpenCV's videoio, loaded now (estimator/input/media.h).
    const auto& video = media::video_module();
    io::OutputBatch outs;  // the clip and its truth: both or none
    io::write_atomically(out, [&](const std::string& tmp) { video.write(tmp, ext, frames, fps, out); });
    io::write_json((fs::path(out).parent_path() / fs::path(out).stem()).string() + ".json", truth);
    outs.commit();
    return;
  }
  const fs::path target(out);
  const fs::path parent = target.has_parent_path() ? target.parent_path() : fs::path(".");
  if (!fs::is_directory(parent, ec)) throw Error(ErrorKind::OutputFailed, "output directory does not exist: " + parent.string());
  if (fs::exists(target, ec)) {
    const bool ours = fs::exists(target / "ground_truth.json", ec);
    const bool empty = fs::is_directory(target, ec) && fs::is_empty(target, ec);
    if (!ours && !empty)
      throw Error(ErrorKind::OutputFailed, "refusing to overwrite " + out + " (not a synth clip folder)");
  }
  const fs::path tmp = parent / ("." + target.filename().string() + ".tmp" + std::to_string(getpid()));
  fs::remove_all(tmp, ec);
  if (!fs::create_directory(tmp, ec)) throw Error(ErrorKind::OutputFailed, "cannot create a folder in " + parent.string());
  try {
    char name[32];
    for (size_t i = 0; i < frames.size(); ++i) {
      io::stop_if_interrupted();
      std::snprintf(name, sizeof name, "frame_%05zu.png", i);
      if (!io::write_image_file(frames[i], (tmp / name).string())) throw Error(ErrorKind::OutputFailed, "cannot write frame " + std::string(name) + " into " + out);
    }
    io::write_json((tmp / "ground_truth.json").string(), truth);
    fs::remove_all(target, ec);
    fs::rename(tmp, target, ec);
    if (ec) throw Error(ErrorKind::OutputFailed, "cannot move the clip into place at " + out + ": " + ec.message());
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
}

}  // namespace ss::est
