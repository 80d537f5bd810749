#include "estimator/method/flow_guided.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"
#include "kernels/resample_along.h"
#include "nn/profiler.h"

namespace ss::est {

const char* sample_fate_name(SampleFate f) {
  switch (f) {
    case SampleFate::Measured: return "measured";
    case SampleFate::FlowTooSmall: return "flow too small";
    case SampleFate::OffFrame: return "footprint leaves the frame";
    case SampleFate::Incoherent: return "flow not coherent";
    case SampleFate::Flat: return "no texture";
    case SampleFate::Ambiguous: return "ambiguous length";
    case SampleFate::OutOfRange: return "blur beyond the model's range";
  }
  return "?";
}

namespace {

// Bilinear flow at (x, y), clamped (the footprint test keeps it inside).
void flow_at(const nn::Tensor& f, double x, double y, double& u, double& v) {
  const int W = f.w(), H = f.h();
  x = std::clamp(x, 0.0, W - 1.0);
  y = std::clamp(y, 0.0, H - 1.0);
  const int x0 = int(x), y0 = int(y), x1 = std::min(x0 + 1, W - 1), y1 = std::min(y0 + 1, H - 1);
  const double fx = x - x0, fy = y - y0;
  auto lerp = [&](int c) {
    return (f.at(c, y0, x0) * (1 - fx) + f.at(c, y0, x1) * fx) * (1 - fy) +
           (f.at(c, y1, x0) * (1 - fx) + f.at(c, y1, x1) * fx) * fy;
  };
  u = lerp(0);
  v = lerp(1);
}

// Whether the oriented footprint (along x across px, its along axis (dx, dy),
// centred on (x, y)) lies at least `border` px inside the W x H frame: its
// four corners do.
bool footprint_inside(double x, double y, double dx, double dy, int along, int across, int border, int W, int H) {
  const double ha = (along - 1) / 2.0, hb = (across - 1) / 2.0;
  for (double a : {-ha, ha})
    for (double b : {-hb, hb}) {
      const double cx = x + a * dx - b * dy, cy = y + a * dy + b * dx;
      if (cx < border || cy < border || cx > W - 1 - border || cy > H - 1 - border) return false;
    }
  return true;
}

// Step 1 for one sample: the footprint's flow statistics decide its fate and
// direction. The footprint is probed at 9 x 3 points of the oriented patch.
void probe_flow(const nn::Tensor& flow, const FlowGuidedParams& p, int along, int across, LengthSample& s) {
  const int H = flow.h(), W = flow.w();
  double u, v;
  flow_at(flow, s.x, s.y, u, v);
  const double c0 = std::hypot(u, v);
  if (!std::isfinite(c0) || c0 <= p.min_flow_px || c0 == 0) {
    s.fate = SampleFate::FlowTooSmall;
    return;
  }
  double dx = u / c0, dy = v / c0;
  if (!footprint_inside(s.x, s.y, dx, dy, along, across, p.border_px, W, H)) {
    s.fate = SampleFate::OffFrame;
    return;
  }
  const double ha = (along - 1) / 2.0, hb = (across - 1) / 2.0;
  double su = 0, sv = 0, mn = std::numeric_limits<double>::infinity(), mx = 0, sm = 0;
  int n = 0;
  for (int i = 0; i < 9; ++i)
    for (int j = 0; j < 3; ++j) {
      const double a = -ha + i * (2 * ha / 8), b = -hb + j * hb;
      double fu, fv;
      flow_at(flow, s.x + a * dx - b * dy, s.y + a * dy + b * dx, fu, fv);
      const double m = std::hypot(fu, fv);
      if (!std::isfinite(m) || m == 0) {
        s.fate = SampleFate::Incoherent;
        return;
      }
      su += fu / m;
      sv += fv / m;
      sm += m;
      mn = std::min(mn, m);
      mx = std::max(mx, m);
      ++n;
    }
  const double R = std::hypot(su, sv) / n;  // mean resultant length of the directions
  const double spread_deg = std::sqrt(std::max(0.0, -2.0 * std::log(std::min(1.0, R)))) * 180.0 / M_PI;
  if (spread_deg > p.max_direction_spread_deg || mx > p.max_magnitude_ratio * mn) {
    s.fate = SampleFate::Incoherent;
    return;
  }
  const double r = std::hypot(su, sv);
  dx = su / r;
  dy = sv / r;
  s.dir_x = float(dx);
  s.dir_y = float(dy);
  s.flow_px = float(sm / n);
  s.fate = SampleFate::Measured;  // so far: the model decides the rest
}

}  // namespace

int effective_stride(int W, int H, const FlowGuidedParams& p) {
  int s = std::max(1, p.stride);
  if (p.max_samples > 0)
    while (int64_t((W + s - 1) / s) * ((H + s - 1) / s) > p.max_samples) ++s;
  return s;
}

FlowGuidedField flow_guided_blur(const ss::RgbImage& img, const nn::Tensor& flow, models::BlurLengthModel& model,
                                 const FlowGuidedParams& p) {
  const int H = img.height, W = img.width;
  if (flow.shape() != nn::Shape{2, H, W})
    throw Error(ErrorKind::BadInput, "flow " + flow.shape().str() + " does not match the " + std::to_string(W) + "x" +
                                         std::to_string(H) + " image");
  if (p.stride < 1) throw Error(ErrorKind::Usage, "the sample stride must be >= 1 px");
  FlowGuidedField out;
  out.fate_counts.assign(kSampleFates, 0);
  const int stride = out.stride = effective_stride(W, H, p);
  const int gw = (W + stride - 1) / stride, gh = (H + stride - 1) / stride;
  out.samples.resize(size_t(gw) * gh);
  {
    nn::ScopedStage st("flow probe");
#pragma omp parallel for schedule(static)
    for (int gy = 0; gy < gh; ++gy)
      for (int gx = 0; gx < gw; ++gx) {
        LengthSample& s = out.samples[size_t(gy) * gw + gx];
        // The cell's centre (clamped for a partial last cell).
        s.x = float(std::min(gx * stride + (stride - 1) / 2.0, W - 1.0));
        s.y = float(std::min(gy * stride + (stride - 1) / 2.0, H - 1.0));
        probe_flow(flow, p, model.along(), model.across(), s);
      }
  }
  // Step 2: the model on every sample that survived.
  std::vector<size_t> idx;
  for (size_t i = 0; i < out.samples.size(); ++i)
    if (out.samples[i].fate == SampleFate::Measured) idx.push_back(i);
  std::vector<double> cx(idx.size()), cy(idx.size()), ct(idx.size()), st(idx.size());
  for (size_t k = 0; k < idx.size(); ++k) {
    const LengthSample& s = out.samples[idx[k]];
    cx[k] = s.x;
    cy[k] = s.y;
    ct[k] = s.dir_x;
    st[k] = s.dir_y;
  }
  std::vector<models::LengthEstimate> est(idx.size());
  const bool check_motion = p.motion_points > 0;
  const nn::Tensor grey = idx.empty() && !check_motion ? nn::Tensor() : models::grey_of(img);  // (1,H,W)
  auto measure = [&](std::vector<double>& x, std::vector<double>& y, std::vector<double>& c, std::vector<double>& s,
                     models::LengthEstimate* e) {
    kernels::OrientedPatches op;
    op.n = int(x.size());
    op.across = model.across();
    op.along = model.along();
    op.cx = x.data();
    op.cy = y.data();
    op.cos_t = c.data();
    op.sin_t = s.data();
    if (op.n > 0) model.measure(grey.data(), H, W, op, e);
  };
  measure(cx, cy, ct, st, est.data());
  // Step 3: what the model cannot measure.
  for (size_t k = 0; k < idx.size(); ++k) {
    LengthSample& s = out.samples[idx[k]];
    s.est = est[k];
    if (!(s.est.contrast >= p.min_contrast)) s.fate = SampleFate::Flat;
    else if (!(s.est.spread <= p.max_spread_px)) s.fate = SampleFate::Ambiguous;
    else if (s.est.length > model.max_length() - p.top_margin_px) s.fate = SampleFate::OutOfRange;
  }
  for (const auto& s : out.samples) out.fate_counts[size_t(s.fate)]++;
  // Step 5: up to across_probes measured samples, evenly spread over them in
  // raster order, read again with the patch turned 90 degrees (its footprint
  // must stay inside the frame too); both readings must be measurable.
  std::vector<size_t> measured;
  for (size_t i = 0; i < out.samples.size(); ++i)
    if (out.samples[i].fate == SampleFate::Measured) measured.push_back(i);
  const size_t n_probe = std::min(measured.size(), size_t(std::max(0, p.across_probes)));
  std::vector<double> px, py, pc, ps;
  std::vector<size_t> probed;
  for (size_t k = 0; k < n_probe; ++k) {
    const size_t i = measured[k * measured.size() / n_probe];
    const LengthSample& s = out.samples[i];
    const double dx = -s.dir_y, dy = s.dir_x;  // across the flow
    if (!footprint_inside(s.x, s.y, dx, dy, model.along(), model.across(), p.border_px, W, H)) continue;
    px.push_back(s.x);
    py.push_back(s.y);
    pc.push_back(dx);
    ps.push_back(dy);
    probed.push_back(i);
  }
  std::vector<models::LengthEstimate> across(px.size());
  measure(px, py, pc, ps, across.data());
  std::vector<double> along_l, across_l, aniso;
  for (size_t k = 0; k < probed.size(); ++k) {
    if (!(across[k].contrast >= p.min_contrast) || !(across[k].spread <= p.max_spread_px)) continue;
    const double l = out.samples[probed[k]].est.length;
    along_l.push_back(l);
    across_l.push_back(across[k].length);
    aniso.push_back(l - across[k].length);
  }
  if (!aniso.empty()) {
    out.evidence.probes = int(aniso.size());
    out.evidence.along_median_px = *median(along_l);
    out.evidence.across_median_px = *median(across_l);
    out.evidence.anisotropy_median_px = *median(aniso);
  }
  // Step 6: the motion check, on a grid inset so that the patch fits in
  // every direction (a disc of the footprint's half-diagonal).
  if (check_motion) {
    const double reach = std::hypot((model.along() - 1) / 2.0, (model.across() - 1) / 2.0) + p.border_px + 1;
    const double x0 = reach, x1 = W - 1 - reach, y0 = reach, y1 = H - 1 - reach;
    if (x1 > x0 && y1 > y0) {
      // nx x ny points in proportion to the inset area, nx * ny <= motion_points.
      const double aspect = (x1 - x0) / (y1 - y0);
      int ny = std::max(1, int(std::sqrt(p.motion_points / aspect)));
      int nx = std::max(1, p.motion_points / ny);
      std::vector<double> mx, my, mc, ms;
      for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i)
          for (int k = 0; k < 4; ++k) {
            mx.push_back(x0 + (x1 - x0) * (i + 0.5) / nx);
            my.push_back(y0 + (y1 - y0) * (j + 0.5) / ny);
            mc.push_back(std::cos(k * M_PI / 4));
            ms.push_back(std::sin(k * M_PI / 4));
          }
      std::vector<models::LengthEstimate> dir(mx.size());
      measure(mx, my, mc, ms, dir.data());
      std::vector<double> blur_px, flow_px;
      int points = 0, unexplained = 0;
      for (size_t q = 0; q + 3 < dir.size(); q += 4) {
        bool ok = true;
        for (int k = 0; k < 4; ++k) ok = ok && dir[q + k].contrast >= p.min_contrast;
        double u, v;
        flow_at(flow, mx[q], my[q], u, v);
        const double f = std::hypot(u, v);
        if (!ok || !std::isfinite(f)) continue;
        ++points;
        // a + b cos 2(theta - theta0) through L(0), L(45), L(90), L(135):
        // 2b cos 2theta0 = L0 - L90, 2b sin 2theta0 = L45 - L135.
        const double c2 = dir[q].length - dir[q + 2].length, s2 = dir[q + 1].length - dir[q + 3].length;
        const double aniso = std::hypot(c2, s2);  // 2b
        // Motion blur is a box along one direction and leaves the other
        // sharp; a smooth gradient (sky, a soft photo) reads long in some
        // direction too, but broadly (a wide length distribution) and long
        // across as well.
        int longest = 0;
        double shortest = dir[q].length;
        for (int k = 1; k < 4; ++k) {
          if (dir[q + k].length > dir[q + longest].length) longest = k;
          shortest = std::min(shortest, double(dir[q + k].length));
        }
        if (aniso < kDirectionalBlurPx || dir[q + longest].spread > kDirectionalMaxSpreadPx ||
            shortest > kDirectionalMaxAcrossPx)
          continue;
        blur_px.push_back(aniso);
        flow_px.push_back(f);
        const double theta0 = 0.5 * std::atan2(s2, c2);
        // Angle between the blur's axis and the flow's, folded to [0, 90] deg.
        double off = f > 0 ? std::abs(std::remainder(std::atan2(v, u) - theta0, M_PI)) * 180 / M_PI : 90;
        if (f < aniso - kMotionLengthTolPx || off > kMotionAngleTolDeg) ++unexplained;
      }
      out.evidence.motion_points = points;
      out.evidence.directional_points = int(blur_px.size());
      out.evidence.unexplained_points = unexplained;
      if (!blur_px.empty()) {
        out.evidence.directional_blur_px = *median(blur_px);
        out.evidence.directional_flow_px = *median(flow_px);
      }
    }
  }
  // Step 4: per-pixel fields.
  const float nan = std::numeric_limits<float>::quiet_NaN();
  out.blur = nn::Tensor::zeros({2, H, W});
  out.length = nn::Tensor::zeros({1, H, W});
  out.confidence = nn::Tensor::zeros({1, H, W});
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const LengthSample& s = out.samples[size_t(y / stride) * gw + x / stride];
      if (s.fate != SampleFate::Measured) {
        out.blur.at(0, y, x) = out.blur.at(1, y, x) = out.length.at(0, y, x) = nan;
        continue;
      }
      const double u = flow.at(0, y, x), v = flow.at(1, y, x), m = std::hypot(u, v);
      // The pixel's own direction; where its flow vanishes, the sample's.
      const double dx = m > 0 ? u / m : s.dir_x, dy = m > 0 ? v / m : s.dir_y;
      out.blur.at(0, y, x) = float(s.est.length * dx);
      out.blur.at(1, y, x) = float(s.est.length * dy);
      out.length.at(0, y, x) = s.est.length;
      out.confidence.at(0, y, x) = s.est.confidence;
    }
  return out;
}

}  // namespace ss::est
