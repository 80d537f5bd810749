// `shutterscope flow IMG1 IMG2 -o OUT.flo`: dense RAFT optical flow between
// two images, as Middlebury .flo and optionally a colour-wheel PNG.
#include <omp.h>
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>

#include "core/error.h"
#include "estimator/cli/cli.h"
#include "estimator/viz/flow_viz.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/io.h"
#include "estimator/input/weights_locator.h"
#include "models/interfaces.h"

namespace ss::cli {
namespace {

// When this executable's static objects were initialised: after the
// dynamic linker has loaded and relocated it, before main(). The start-up
// line's wall time counts from here (the linking before it is in the CPU
// time).
const auto g_initialised_at = std::chrono::steady_clock::now();

struct FlowArgs {
  std::string img1, img2, out, png, weights;
  FlowCliOptions flow;
  TraceCliOptions trace;
  CommonOptions common;
};

void run_flow(FlowArgs& a) {
  apply_common_options(a.common);
  io::check_output_file(a.out);
  if (!a.png.empty()) io::check_output_file(a.png);
  if (!a.trace.path.empty()) io::check_output_file(a.trace.path);
  io::prefetch_weights(a.weights, models::ModelKind::OpticalFlow);  // read in a child while the images decode
  const ss::RgbImage im1 = io::load_rgb(a.img1);
  const ss::RgbImage im2 = io::load_rgb(a.img2);
  if (im1.width != im2.width || im1.height != im2.height)
    throw Error(ErrorKind::BadInput, "images differ in size: " + a.img1 + " is " + std::to_string(im1.width) + "x" +
                                         std::to_string(im1.height) + ", " + a.img2 + " is " +
                                         std::to_string(im2.width) + "x" + std::to_string(im2.height));
  if (im1.width < models::kFlowMinSide || im1.height < models::kFlowMinSide)
    throw Error(ErrorKind::BadInput, "images are " + std::to_string(im1.width) + "x" + std::to_string(im1.height) +
                                         ", RAFT needs at least " + std::to_string(models::kFlowMinSide) +
                                         " px in each dimension");
  const models::FlowOptions opt = a.flow.to_flow_options();
  const std::string weights =
      a.weights.empty() ? io::find_default_weights(models::ModelKind::OpticalFlow) : a.weights;
  auto model = models::load_flow_model(weights, opt);
  if (a.common.profile) {
    // What the process spent before the network (dynamic linking, option
    // parsing, image decoding, weight loading), as CPU time since exec: wall
    // time on a shared machine says more about its neighbours (BENCHMARKS.md,
    // "Start-up"). The weight reader's child (nn/weights.h) is counted too:
    // it has been reaped by now. The wall time follows, for idle machines.
    const auto cpu_ms = [](const rusage& ru) {
      return (ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) * 1e3 + (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) / 1e3;
    };
    rusage ru{}, children{};
    getrusage(RUSAGE_SELF, &ru);
    getrusage(RUSAGE_CHILDREN, &children);
    const double self_ms = cpu_ms(ru), child_ms = cpu_ms(children);
    const double wall_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - g_initialised_at).count();
    std::fprintf(stderr,
                 "start-up: %.1f ms CPU before the network (%.1f in this process, %.1f in the weight reader; since "
                 "exec; peak RSS %ld MiB); %.1f ms wall since the executable was loaded\n",
                 self_ms + child_ms, self_ms, child_ms, ru.ru_maxrss / 1024, wall_ms);
  }
  // The trace is written under a temporary name while the model runs and
  // renamed last, after the other outputs.
  std::unique_ptr<io::TraceFile> trace = start_trace(a.trace, "flow");
  if (trace) {
    add_trace_model(*trace, "", model->name(), weights);
    trace->attr("image1_path", a.img1);
    trace->attr("image2_path", a.img2);
    add_trace_flow_settings(*trace, a.flow);
    trace->image("image1", im1);
    trace->image("image2", im2);
    model->set_trace(trace.get());
  }

  const auto t0 = std::chrono::steady_clock::now();
  const nn::Tensor flow = model->flow(im1, im2);  // (2, H, W)
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  model->set_trace(nullptr);

  io::stop_if_interrupted();
  io::OutputBatch outs;  // all outputs or none
  io::write_flo(a.out, flow);
  if (!a.png.empty()) io::save_rgb(viz::flow_to_rgb(flow), a.png);
  if (trace) trace->commit();
  outs.commit();
  double mean = 0;
  for (int y = 0; y < flow.h(); ++y)
    for (int x = 0; x < flow.w(); ++x) mean += std::hypot(flow.at(0, y, x), flow.at(1, y, x));
  mean /= double(flow.plane());
  char line[512];
  std::snprintf(line, sizeof line, "%s %dx%d, %d iterations, %.2f s, %d threads, mean |f| %.3f px -> %s%s%s",
                model->name().c_str(), flow.w(), flow.h(), a.flow.iters, secs, omp_get_max_threads(), mean, a.out.c_str(),
                a.png.empty() ? "" : ", ", a.png.c_str());
  io::console() << line << "\n";
  finish_common_options(a.common);
}

SubcommandRegistrar reg(10, [](CLI::App& app) {
  auto a = std::make_shared<FlowArgs>();
  CLI::App* c = app.add_subcommand("flow", "Dense optical flow between two images (RAFT), as .flo and a colour PNG");
  c->add_option("IMG1", a->img1, "First image")->required();
  c->add_option("IMG2", a->img2, "Second image (the flow maps IMG1 pixels into it)")->required();
  c->add_option("-o,--output", a->out, "Output Middlebury .flo file")->required();
  c->add_option("--png", a->png, "Also write the Middlebury colour-wheel visualisation (PNG)");
  c->add_option("--weights", a->weights, "RAFT weight file (.h5 from weights-tools/convert.py); default raft-small.h5");
  add_flow_options(c, a->flow);
  add_trace_options(c, a->trace, /*with_pairs=*/false);
  add_common_options(c, a->common);
  c->callback([a] { run_flow(*a); });
});

}  // namespace
}  // namespace ss::cli
