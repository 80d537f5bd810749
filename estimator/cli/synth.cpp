// `shutterscope synth OUT`: a clip with known exposure fraction (see estimator/synth/synth.h).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <random>

#include "core/error.h"
#include "estimator/cli/cli.h"
#include "estimator/cli/option_rules.h"
#include "estimator/input/io.h"
#include "estimator/synth/synth.h"
#include "estimator/input/video.h"
#include "estimator/input/weights_locator.h"
#include "models/interfaces.h"

namespace ss::cli {
namespace {

struct SynthArgs {
  std::string out, source, subset, interp_method = "blend", weights, tone = "srgb";
  est::SynthSpec spec;
  int objects = 2;
  double object_speed = 6;
  bool no_noise = false;
  bool quiet = false;
};

void run_synth(SynthArgs& a, bool crf_given) {
  // Checked before any rendering: a CRF for the default writer would be silently ignored.
  if (crf_given && a.spec.codec.empty()) throw Error(ErrorKind::Usage, "synth: --crf needs --codec h264|h265");
  ss::RgbImage src;
  std::mt19937_64 rng(a.spec.seed);
  if (a.source.empty()) {
    src = est::procedural_texture(a.spec.width, a.spec.height, a.spec.seed);
  } else if (std::filesystem::is_directory(a.source)) {
    // A folder of photos: the seed picks one, so a benchmark of many seeds uses many photos.
    const auto files = est::list_image_files(a.source);
    if (files.empty()) throw Error(ErrorKind::BadInput, "no image files in " + a.source);
    src = io::load_rgb(files[size_t(rng() % files.size())]);
  } else {
    src = io::load_rgb(a.source);
  }
  a.spec.noise = !a.no_noise;
  std::uniform_real_distribution<double> U(0, 1);
  const double bs = std::max({1.0, 1.1 * a.spec.width / src.width, 1.1 * a.spec.height / src.height});
  for (int i = 0; i < a.objects; ++i) {
    est::SynthObject o;
    o.radius = (0.06 + 0.08 * U(rng)) * std::min(a.spec.width, a.spec.height);
    o.x0 = o.radius + U(rng) * (a.spec.width - 2 * o.radius);
    o.y0 = o.radius + U(rng) * (a.spec.height - 2 * o.radius);
    const double dir = 2 * M_PI * U(rng);
    o.vx = a.object_speed * std::cos(dir);
    o.vy = a.object_speed * std::sin(dir);
    // Texture from another part of the same photo, so the object is as textured as the scene.
    o.tex_x = o.radius / bs + U(rng) * std::max(1.0, src.width - 2 * o.radius / bs);
    o.tex_y = o.radius / bs + U(rng) * std::max(1.0, src.height - 2 * o.radius / bs);
    a.spec.objects.push_back(o);
  }
  a.spec.tone = a.tone == "filmic" ? est::SynthSpec::Tone::Filmic : est::SynthSpec::Tone::Srgb;
  a.spec.interp_method = a.interp_method == "warp" ? est::SynthSpec::Interp::Warp : est::SynthSpec::Interp::Blend;
  est::SynthRenderer r(a.spec, src);
  // Warping interpolation moves the frames along the project's own RAFT flow.
  std::unique_ptr<models::OpticalFlowModel> raft;
  est::FlowFunction flow;
  if (a.spec.interp_factor > 1 && a.spec.interp_method == est::SynthSpec::Interp::Warp) {
    raft = models::load_flow_model(
        a.weights.empty() ? io::find_default_weights(models::ModelKind::OpticalFlow) : a.weights,
        models::FlowOptions{});
    flow = [&raft](const ss::RgbImage& x, const ss::RgbImage& y) { return raft->flow(x, y); };
  }
  nlohmann::json truth;
  const auto frames = r.render_clip(&truth, flow);
  if (!a.subset.empty()) truth["subset"] = a.subset;
  est::write_clip(frames, truth, a.spec.fps / a.spec.drop, a.out, a.spec.codec, a.spec.crf);
  if (!a.quiet)
    io::console() << "wrote " << frames.size() << " frames to " << a.out << " (alpha " << double(truth["alpha"])
              << ", fps " << double(truth["fps"]) << ", " << r.subframes() << " sub-frames per frame)\n";
}

SubcommandRegistrar reg(40, [](CLI::App& app) {
  auto args = std::make_shared<SynthArgs>();
  CLI::App* c = app.add_subcommand("synth", "Make a synthetic clip with a known shutter angle (PNG folder or video + ground-truth JSON)");
  c->add_option("OUT", args->out, "Output: a folder (PNG frames + ground_truth.json) or a .avi/.mkv (lossless FFV1) / .mp4 (H.264) file")
      ->required();
  auto& s = args->spec;
  c->add_option("--source", args->source, "Sharp photo, or a folder of photos (the seed picks one); default: procedural texture");
  add_number(c, "--width", s.width, "Frame width")->capture_default_str();
  add_number(c, "--height", s.height, "Frame height")->capture_default_str();
  add_number(c, "--frames", s.frames, "Frames to render (before --duplicate/--insert-blended)")->capture_default_str();
  add_number(c, "--fps", s.fps, "Frame rate")->capture_default_str();
  add_number(c, "--alpha", s.alpha, "Exposure fraction (shutter angle / 360)")->capture_default_str();
  add_number(c, "--seed", s.seed, "Random seed (objects, noise, photo choice)")->capture_default_str();
  add_number(c, "--pan-x", s.pan_x, "Camera pan: content velocity x, px/frame")->capture_default_str();
  add_number(c, "--pan-y", s.pan_y, "Camera pan: content velocity y, px/frame")->capture_default_str();
  add_number(c, "--accel", s.accel, "Relative pan velocity change per frame (slowly varying motion)")->capture_default_str();
  add_number(c, "--zoom", s.zoom, "Zoom, log scale per frame")->capture_default_str();
  add_number(c, "--rotation", s.rotation_deg, "Rotation, degrees per frame")->capture_default_str();
  add_number(c, "--objects", args->objects, "Independently moving textured discs")->capture_default_str();
  add_number(c, "--object-speed", args->object_speed, "Their speed, px/frame")->capture_default_str();
  c->add_flag("--no-noise", args->no_noise, "No sensor noise");
  add_number(c, "--full-well", s.full_well, "Electrons at full white (shot noise)")->capture_default_str();
  add_number(c, "--read-noise", s.read_noise, "Read noise, electrons")->capture_default_str();
  c->add_flag("--stabilise", s.stabilise,
              "Translate every frame after its exposure by the camera pan (electronic stabilisation): the blur stays, "
              "the motion between frames goes");
  add_number(c, "--drop", s.drop, "Keep every K-th rendered frame (alpha' = alpha/K)")->capture_default_str();
  add_number(c, "--duplicate", s.duplicate, "Repeat every K-th frame (0: off)")->capture_default_str();
  add_number(c, "--delete-factor", s.delete_factor,
                "Delete K-1 of every K frames between output frames --delete-from and --delete-to (1: off)")
      ->capture_default_str();
  add_number(c, "--delete-from", s.delete_from, "First output frame of the deleted segment")->capture_default_str();
  add_number(c, "--delete-to", s.delete_to, "Output frame where the deleted segment ends (exclusive)")
      ->capture_default_str();
  add_number(c, "--insert-blended", s.insert_blended, "Insert a 50/50 blend after every K-th frame (0: off)")
      ->capture_default_str();
  add_number(c, "--duplicate-from", s.duplicate_from, "--duplicate only from this rendered frame on")
      ->capture_default_str();
  add_number(c, "--duplicate-to", s.duplicate_to, "--duplicate only before this rendered frame (0: to the end)")
      ->capture_default_str();
  add_number(c, "--interpolate", s.interp_factor,
                "Interpolate M-fold between rendered frames --interpolate-from and --interpolate-to (1: off)")
      ->capture_default_str();
  add_number(c, "--interpolate-from", s.interp_from, "First rendered frame of the interpolated segment")
      ->capture_default_str();
  add_number(c, "--interpolate-to", s.interp_to, "Rendered frame where the interpolated segment ends (exclusive)")
      ->capture_default_str();
  c->add_option("--interpolate-method", args->interp_method,
                "blend (weighted average of the two frames) or warp (both frames moved along the RAFT flow)")
      ->check(CLI::IsMember({"blend", "warp"}))
      ->capture_default_str();
  c->add_option("--weights", args->weights, "RAFT weight file for --interpolate-method warp (default: raft-small.h5)");
  add_number(c, "--shake", s.shake,
             "Hand-held shake: smooth random camera offset of at most PX per axis (1-8 Hz), followed within each exposure")
      ->capture_default_str();
  add_number(c, "--rolling-shutter", s.rolling_shutter,
             "Rolling shutter readout as a fraction of the frame interval: row y opens R*y/height frames later")
      ->capture_default_str();
  c->add_option("--tone", args->tone, "Camera tone curve: srgb or filmic (an S-curve on sRGB)")
      ->check(CLI::IsMember({"srgb", "filmic"}))
      ->capture_default_str();
  add_number(c, "--denoise", s.denoise, "In-camera denoise: blend weight towards a 5x5 bilateral filter")
      ->capture_default_str();
  add_number(c, "--sharpen", s.sharpen, "In-camera sharpening: unsharp-mask gain")->capture_default_str();
  c->add_option("--codec", s.codec, "Encode the .mp4/.mkv with ffmpeg: h264 (libx264) or h265 (libx265), yuv420p")
      ->check(CLI::IsMember({"h264", "h265"}));
  add_number(c, "--crf", s.crf, "CRF of --codec")->capture_default_str();
  c->add_flag("--mirror-photo", s.mirror_photo,
              "The photo continues mirrored beyond its edges, so a long pan never runs off it");
  c->add_option("--subset", args->subset, "Column name for `eval` (default: the alpha)");
  c->add_flag("--quiet", args->quiet, "Print nothing on success");
  c->callback([args, c]() { run_synth(*args, c->count("--crf") > 0); });
});

}  // namespace
}  // namespace ss::cli
