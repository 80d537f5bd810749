// estimate --viz: the pictures of one run (the alpha histogram, box plot and
// timeline; the most typical pair's frame with its patch, its flow and blur
// fields, and a close-up of which pixels passed the method's tests).
#include "estimator/viz/estimate_viz.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "estimator/input/io.h"
#include "estimator/report/format.h"
#include "estimator/viz/blur_viz.h"
#include "estimator/viz/canvas.h"
#include "estimator/viz/charts.h"
#include "estimator/viz/flow_viz.h"

namespace ss::viz {

namespace fs = std::filesystem;

namespace {

std::string fmt(const char* f, double v) { return est::format_number(f, v); }

ss::RgbImage crop(const ss::RgbImage& img, int x0, int y0, int w, int h) {
  ss::RgbImage c;
  c.width = w;
  c.height = h;
  c.rgb.resize(size_t(w) * h * 3);
  for (int y = 0; y < h; ++y)
    std::copy_n(img.rgb.begin() + (size_t(y0 + y) * img.width + x0) * 3, size_t(w) * 3, c.rgb.begin() + size_t(y) * w * 3);
  return c;
}

nn::Tensor crop(const nn::Tensor& t, int x0, int y0, int w, int h) {
  nn::Tensor c = nn::Tensor::zeros({t.c(), h, w});  // (C,h,w)
  for (int ch = 0; ch < t.c(); ++ch)
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) c.at(ch, y, x) = t.at(ch, y0 + y, x0 + x);
  return c;
}

// One labelled panel, scaled by an integer factor (nearest: pixels stay visible).
Canvas panel(const ss::RgbImage& img, int scale, const std::string& title, const est::Patch* p, int ox, int oy,
             const std::vector<std::string>& caption = {}) {
  Canvas big = Canvas(img).upscaled(scale);
  if (p)
    big.rectangle({(p->x - ox) * scale, (p->y - oy) * scale},
                  {(p->x - ox + p->size) * scale - 1, (p->y - oy + p->size) * scale - 1}, {255, 255, 255}, 2);
  Canvas out(big.width(), big.height() + 28 + 20 * int(caption.size()), {255, 255, 255});
  out.paste(big, 0, 28);
  out.text(title, {4, 20}, 0.5, {30, 30, 30});
  for (size_t i = 0; i < caption.size(); ++i)
    out.text(caption[i], {4, 28 + big.height() + 16 + 20 * int(i)}, 0.45, {30, 30, 30});
  return out;
}

Canvas hconcat_padded(const std::vector<Canvas>& parts) {
  int h = 0, w = 0;
  for (const auto& p : parts) h = std::max(h, p.height()), w += p.width() + 10;
  Canvas out(w, h, {255, 255, 255});
  int x = 0;
  for (const auto& p : parts) {
    out.paste(p, x, 0);
    x += p.width() + 10;
  }
  return out;
}

}  // namespace

void write_estimate_viz(const std::string& viz_dir, const std::string& input, const std::vector<est::FrameRecord>& recs,
                        const est::Aggregate& agg, const est::MethodParams& method,
                        models::OpticalFlowModel& flow_model, est::BlurSource& blur_source) {
  io::make_output_folder(viz_dir);
  const fs::path dir(viz_dir);
  std::vector<double> vals;
  std::vector<int64_t> frames;
  std::vector<std::optional<double>> series;
  for (const auto& r : recs) {
    frames.push_back(r.frame);
    series.push_back(r.alpha);
    if (r.alpha) vals.push_back(*r.alpha);
  }
  io::save_rgb(histogram_chart(vals, "alpha_patch over " + std::to_string(vals.size()) + " frame pairs",
                                    "alpha_patch (exposure fraction)"),
               (dir / "alpha_histogram.png").string());
  io::save_rgb(box_chart(vals, "alpha_patch: box plot", "alpha_patch (exposure fraction)"),
               (dir / "alpha_boxplot.png").string());
  io::save_rgb(timeline_chart(frames, series, "alpha_patch per frame (x: no estimate; band: 95% interval)",
                                   "alpha_patch", agg.alpha, std::make_pair(agg.interval.lo, agg.interval.hi)),
               (dir / "alpha_timeline.png").string());
  // The frame whose alpha_patch is nearest the median (earliest on ties):
  // the most typical one to look at.
  const est::FrameRecord* pick = nullptr;
  for (const auto& r : recs)
    if (r.alpha && (!pick || std::abs(*r.alpha - *agg.alpha) < std::abs(*pick->alpha - *agg.alpha))) pick = &r;
  if (!pick) return;
  est::InputInfo info;
  auto src = est::open_input(input, &info, {});
  est::PairReader reader(*src, {pick->frame, 1, 1});
  ss::RgbImage f0, f1;
  int64_t j;
  if (!reader.next(j, f0, f1)) return;
  const nn::Tensor flow = flow_model.flow(f0, f1);  // (2,H,W)
  const nn::Tensor blur = blur_for_display(blur_source.blur(f0, flow).blur);  // (2,H,W)
  const est::Patch& p = pick->patches.front();
  // Whole frame with the patch.
  {
    Canvas m(f0);
    for (const auto& q : pick->patches) {
      m.rectangle({q.x - 2, q.y - 2}, {q.x + q.size + 1, q.y + q.size + 1}, {0, 0, 0}, 3);
      m.rectangle({q.x - 1, q.y - 1}, {q.x + q.size, q.y + q.size}, {255, 230, 0}, 2);
    }
    const std::string label = "frame " + std::to_string(pick->frame) + ": alpha_patch " + fmt("%.3f", *pick->alpha) +
                              ", " + std::to_string(pick->patch_valid) + " valid px in the " + std::to_string(p.size) +
                              "x" + std::to_string(p.size) + " patch";
    m.rectangle({0, 0}, {m.width(), 26}, {0, 0, 0}, kFilled);
    m.text(label, {6, 18}, 0.5, {255, 255, 255});
    io::save_rgb(m.to_rgb(), (dir / "patch_on_frame.png").string());
  }
  // Full-frame flow and blur fields.
  io::save_rgb(flow_to_rgb(flow), (dir / "flow.png").string());
  io::save_rgb(blur_to_rgb(blur, 0, true), (dir / "blur.png").string());
  // Close-up around the patch: frame, flow, blur, and which pixels passed.
  const int side = std::min({std::max(3 * p.size, 96), f0.width, f0.height});
  const int x0 = std::clamp(p.x + p.size / 2 - side / 2, 0, f0.width - side);
  const int y0 = std::clamp(p.y + p.size / 2 - side / 2, 0, f0.height - side);
  const int scale = std::max(1, 288 / side);
  const nn::Tensor fc = crop(flow, x0, y0, side, side);  // (2,side,side)
  const nn::Tensor bc = crop(blur, x0, y0, side, side);  // (2,side,side)
  auto tests = est::classify_pixels(fc, bc, method.max_angle_deg, method.min_blur_px);
  // The border margin is the frame's, not the close-up's.
  const est::BorderMargin& band = pick->border;
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x)
      if (band.contains(x0 + x, y0 + y, f0.width, f0.height)) tests[size_t(y) * side + x] = est::PixelTest::InBorder;
  const float blur_len = blur_auto_max_len(bc);
  ss::RgbImage mask = crop(f0, x0, y0, side, side);
  static const uint8_t colors[est::kPixelTests][3] = {{40, 200, 60}, {60, 60, 60}, {120, 120, 120}, {220, 60, 40},
                                                       {240, 170, 0},  {255, 0, 255}, {60, 60, 60},
                                                       {0, 90, 200}};
  for (size_t i = 0; i < tests.size(); ++i)
    for (int c = 0; c < 3; ++c)
      mask.rgb[3 * i + c] = uint8_t((mask.rgb[3 * i + c] + 3 * colors[size_t(tests[i])][c]) / 4);
  const std::vector<Canvas> parts = {
      panel(crop(f0, x0, y0, side, side), scale, "frame " + std::to_string(pick->frame), &p, x0, y0),
      panel(flow_to_rgb(fc), scale, "flow (mean " + fmt("%.1f", pick->mean_flow_px) + " px)", &p, x0, y0),
      panel(blur_field_rgb(bc, blur_len, true, 12), scale,
            "blur (mean " + fmt("%.1f", pick->mean_blur_px) + " px)", &p, x0, y0),
      panel(mask, scale, "pixel tests (phi = " + fmt("%.0f", method.max_angle_deg) + " deg)", &p, x0, y0,
            {"green: valid", "dark/light grey: |f| <= 1 / |K| <= " + fmt("%.2f", method.min_blur_px),
             "red: |K| > |f|", "orange: angle > phi", "blue: border margin"}),
      // The blur key at its own size: scaled with the close-ups it would be
      // wider than the field it explains.
      panel(blur_key_rgb(blur_len, 150), 1, "blur key", nullptr, 0, 0)};
  io::save_rgb(hconcat_padded(parts).to_rgb(), (dir / "patch_fields.png").string());
}


}  // namespace ss::viz
