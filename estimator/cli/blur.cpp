// `shutterscope blur IMG -o OUT.h5`: the per-pixel linear blur field of one
// image, as HDF5 and optionally a colour PNG, by one of two sources:
//   * the paper's classifier (Gong et al.), direction and length from IMG alone;
//   * with --direction DEG or --along FLOW.flo, the flow-guided length model:
//     the blur's direction is given (DEG in image axes, x to the right, y
//     down, degrees from +x towards +y; or the flow's direction per pixel)
//     and its length along that direction is measured on a grid of samples
//     (estimator/method/flow_guided.h).
//
// OUT.h5: dataset `blur` (H, W, 2) float32 = (kx, ky) px (paper: kx >= 0,
// modulo pi; flow-guided: along the given direction), dataset `confidence`
// (H, W) float32 in [0, 1]; flow-guided also `length` (H, W) px. Pixels the
// flow-guided source could not measure are NaN in `blur` and `length`. Root
// attributes name the image, the weights (path, model name, variant,
// source_sha256, converter_version) and the settings.
#include <hdf5.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <vector>

#include "core/error.h"
#include "estimator/viz/blur_viz.h"
#include "estimator/viz/canvas.h"
#include "estimator/cli/cli.h"
#include "estimator/cli/option_rules.h"
#include "estimator/method/flow_guided.h"
#include "estimator/input/blur_h5.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/io.h"
#include "estimator/input/weights_locator.h"
#include "models/interfaces.h"
#include "nn/hdf5_util.h"
#include "nn/weights.h"

namespace ss::cli {
namespace {

struct BlurArgs {
  std::string img, out, png, weights, decode = "subpixel", direction, along;
  bool arrows = false;
  int tile = 0;
  int stride = est::FlowGuidedParams{}.stride;
  TraceCliOptions trace;
  CommonOptions common;
};

// --direction DEG: a number of degrees, nothing else.
double parse_degrees(const std::string& s) {
  try {
    std::size_t used = 0;
    const double d = std::stod(s, &used);
    if (used == s.size() && std::isfinite(d)) return d;
  } catch (const std::exception&) {
  }
  throw Error(ErrorKind::Usage, "--direction must be a number of degrees, got '" + s + "'");
}

// The direction field of --direction / --along: (2,H,W) unit vectors.
nn::Tensor direction_field(const BlurArgs& a, int W, int H) {
  nn::Tensor f = nn::Tensor::zeros({2, H, W});  // (2,H,W)
  if (!a.direction.empty()) {
    const double rad = parse_degrees(a.direction) * M_PI / 180.0;
    std::fill_n(f.channel(0), f.plane(), float(std::cos(rad)));
    std::fill_n(f.channel(1), f.plane(), float(std::sin(rad)));
    return f;
  }
  const nn::Tensor flow = io::read_flo(a.along);  // (2,h,w)
  if (flow.h() != H || flow.w() != W)
    throw Error(ErrorKind::BadInput, "--along flow is " + std::to_string(flow.w()) + "x" + std::to_string(flow.h()) +
                                         ", the image is " + std::to_string(W) + "x" + std::to_string(H) + ": " + a.along);
  for (std::size_t i = 0; i < f.plane(); ++i) {
    const float u = flow.channel(0)[i], v = flow.channel(1)[i];
    if (!std::isfinite(u) || !std::isfinite(v))
      throw Error(ErrorKind::BadInput, "--along flow has a NaN or infinite value at pixel (" +
                                           std::to_string(i % W) + ", " + std::to_string(i / W) + "): " + a.along);
    const float m = std::hypot(u, v);
    // A pixel without motion has no direction: the probe skips it.
    f.channel(0)[i] = m > 0 ? u / m : 0.f;
    f.channel(1)[i] = m > 0 ? v / m : 0.f;
  }
  return f;
}

// The weights' identity for the output's provenance: an attribute of the
// file just loaded ("" when absent), from the attributes the load kept (no
// second read).
std::function<std::string(const char*)> weights_attr(const std::string& weights) {
  return [attrs = nn::WeightStore::read_attrs(weights)](const char* k) {
    const auto it = attrs.find(k);
    return it == attrs.end() ? std::string() : it->second;
  };
}

void run_blur_flow_guided(BlurArgs& a, const ss::RgbImage& img) {
  if (a.stride < 1) throw Error(ErrorKind::Usage, "--stride must be >= 1");
  const nn::Tensor dir = direction_field(a, img.width, img.height);  // (2,H,W)
  const std::string weights = a.weights.empty() ? io::find_default_weights(models::ModelKind::BlurLength) : a.weights;
  auto model = models::load_blur_length_model(weights);
  const auto attr = weights_attr(weights);
  est::FlowGuidedParams p;
  p.stride = a.stride;
  p.min_flow_px = 0;  // a direction, not a motion: every pixel with one is measured
  p.max_samples = 0;  // one image: the grid is as dense as --stride says
  p.across_probes = 0;  // the frame-level evidence is the estimator's, not this command's
  p.motion_points = 0;
  std::unique_ptr<io::TraceFile> trace = start_trace(a.trace, "blur");
  if (trace) {
    add_trace_model(*trace, "", model->name(), weights);
    trace->attr("image_path", a.img);
    trace->attr("direction", a.direction.empty() ? "per pixel from " + a.along : a.direction + " deg");
    trace->attr("stride", int64_t(p.stride));
    trace->image("image", img);
    model->set_trace(trace.get());
  }
  const auto t0 = std::chrono::steady_clock::now();
  const est::FlowGuidedField g = est::flow_guided_blur(img, dir, *model, p);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  model->set_trace(nullptr);
  if (trace) trace->record("length", g.length.reshaped({1, g.length.h(), g.length.w()}), {"flow_guided_blur"});
  models::BlurField f{g.blur, g.confidence};
  io::stop_if_interrupted();
  io::OutputBatch outs;  // all outputs or none
  io::write_blur_h5(a.out, f, &g.length,
                {{"format", "shutterscope-blur"},
                 {"format_version", "1"},
                 {"image", a.img},
                 {"source", "flow-guided"},
                 {"direction", a.direction.empty() ? std::string("per pixel from ") + a.along : a.direction + " deg"},
                 {"weights", weights},
                 {"weights_model", model->name()},
                 {"weights_variant", attr("variant")},
                 {"weights_source_sha256", attr("source_sha256")},
                 {"weights_converter_version", attr("converter_version")},
                 {"stride", std::to_string(p.stride)},
                 {"units", "px; length along the given direction (NaN: not measured); blur = length x direction"},
                 {"shutterscope_version", SS_VERSION}});
  if (!a.png.empty()) io::save_rgb(viz::blur_to_rgb(viz::blur_for_display(g.blur), 0.f, a.arrows), a.png);
  if (trace) trace->commit();
  outs.commit();
  std::vector<float> len;
  for (std::size_t i = 0; i < g.length.numel(); ++i)
    if (!std::isnan(g.length.data()[i])) len.push_back(g.length.data()[i]);
  const int64_t measured = g.fate_counts[size_t(est::SampleFate::Measured)];
  char line[512];
  if (len.empty()) {
    std::snprintf(line, sizeof line, "%s %dx%d, %.2f s: no sample measurable (%zu samples) -> %s", model->name().c_str(),
                  img.width, img.height, secs, g.samples.size(), a.out.c_str());
  } else {
    std::nth_element(len.begin(), len.begin() + len.size() / 2, len.end());
    std::snprintf(line, sizeof line, "%s %dx%d, %.2f s, %d threads, %lld of %zu samples measured, median length %.2f px -> %s%s%s",
                  model->name().c_str(), img.width, img.height, secs, omp_get_max_threads(), (long long)measured,
                  g.samples.size(), len[len.size() / 2], a.out.c_str(), a.png.empty() ? "" : ", ", a.png.c_str());
  }
  io::console() << line << "\n";
}

void run_blur(BlurArgs& a) {
  apply_common_options(a.common);
  io::check_output_file(a.out);
  if (!a.png.empty()) {
    io::check_output_file(a.png);
    viz::check_drawing_available();  // before the work, not after it
  }
  if (!a.trace.path.empty()) {
    io::check_output_file(a.trace.path);
    // The paper's classifier has no trace points yet (docs/ARCHITECTURE.md, "Audit trace").
    if (a.direction.empty() && a.along.empty())
      throw Error(ErrorKind::Usage, "--trace needs --direction or --along (the flow-guided length model)");
  }
  if (a.tile < 0) throw Error(ErrorKind::Usage, "--tile must be >= 0");
  if (!a.direction.empty() && !a.along.empty()) throw Error(ErrorKind::Usage, "give --direction or --along, not both");
  if (!a.direction.empty()) parse_degrees(a.direction);  // before any file is read
  const bool guided = !a.direction.empty() || !a.along.empty();
  // Read in a child while the image decodes.
  io::prefetch_weights(a.weights, guided ? models::ModelKind::BlurLength : models::ModelKind::Blur);
  const ss::RgbImage img = io::load_rgb(a.img);
  if (guided) {
    run_blur_flow_guided(a, img);
    finish_common_options(a.common);
    return;
  }
  const std::string weights = a.weights.empty() ? io::find_default_weights(models::ModelKind::Blur) : a.weights;
  models::BlurOptions opt;
  opt.decode = a.decode == "argmax" ? models::BlurDecode::Argmax : models::BlurDecode::Subpixel;
  opt.tile = a.tile;
  auto model = models::load_blur_model(weights, opt);
  const auto attr = weights_attr(weights);

  const auto t0 = std::chrono::steady_clock::now();
  const models::BlurField f = model->blur(img);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  io::stop_if_interrupted();
  io::OutputBatch outs;  // all outputs or none
  io::write_blur_h5(a.out, f, nullptr,
                {{"format", "shutterscope-blur"},
                 {"format_version", "1"},
                 {"image", a.img},
                 {"weights", weights},
                 {"weights_model", model->name()},
                 {"weights_variant", attr("variant")},
                 {"weights_source_sha256", attr("source_sha256")},
                 {"weights_converter_version", attr("converter_version")},
                 {"decoder", a.decode},
                 {"tile", std::to_string(a.tile)},
                 {"units", "px; blur = (kx, ky) displacement during the exposure, kx >= 0 (modulo pi)"},
                 {"shutterscope_version", SS_VERSION}});
  if (!a.png.empty()) io::save_rgb(viz::blur_to_rgb(f.blur, 0.f, a.arrows), a.png);
  outs.commit();
  std::vector<float> len(f.blur.plane());
  double conf = 0;
  for (std::size_t i = 0; i < len.size(); ++i) {
    len[i] = std::hypot(f.blur.data()[i], f.blur.data()[len.size() + i]);
    conf += f.confidence.data()[i];
  }
  std::nth_element(len.begin(), len.begin() + len.size() / 2, len.end());
  char line[512];
  std::snprintf(line, sizeof line, "%s %dx%d, %s decoder, %.2f s, %d threads, median |K| %.2f px, mean confidence %.3f -> %s%s%s",
                model->name().c_str(), img.width, img.height, a.decode.c_str(), secs, omp_get_max_threads(),
                len[len.size() / 2], conf / double(len.size()), a.out.c_str(), a.png.empty() ? "" : ", ",
                a.png.c_str());
  io::console() << line << "\n";
  finish_common_options(a.common);
}

SubcommandRegistrar reg(20, [](CLI::App& app) {
  auto a = std::make_shared<BlurArgs>();
  CLI::App* c = app.add_subcommand("blur", "Per-pixel linear motion blur (length and direction) of one image, as HDF5 and a colour PNG");
  c->add_option("IMG", a->img, "Input image")->required();
  c->add_option("-o,--output", a->out, "Output HDF5: blur (H,W,2) px and confidence (H,W)")->required();
  c->add_option("--png", a->png, "Also write a colour map: hue = direction modulo 180 deg, brightness = length");
  c->add_flag("--arrows", a->arrows, "Overlay the blur segments on the PNG");
  add_number(c, "--direction", a->direction,
                "Measure the blur's length along this direction, degrees in image axes (x right, y down; 0 = +x, 90 = +y)");
  c->add_option("--along", a->along, "Measure the blur's length along the direction of this flow (.flo, same size as IMG)");
  add_number(c, "--stride", a->stride, "With --direction/--along: px between length samples")->capture_default_str();
  c->add_option("--weights", a->weights,
                "Weight file (.h5); default blurnet.h5, or blurlength.h5 with --direction/--along, from the weight search path");
  c->add_option("--decode", a->decode, "argmax: class centres; subpixel: probability-weighted mean around the argmax")
      ->check(CLI::IsMember({"argmax", "subpixel"}))
      ->capture_default_str();
  add_number(c, "--tile", a->tile, "Tile side in px (>= 144; 0 = whole frame) to bound memory; output is identical");
  add_trace_options(c, a->trace, /*with_pairs=*/false);
  add_common_options(c, a->common);
  c->callback([a] { run_blur(*a); });
});

}  // namespace
}  // namespace ss::cli
