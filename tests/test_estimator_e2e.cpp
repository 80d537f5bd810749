// The estimator end to end with the official RAFT-small and exact blur vectors
// (TruthBlurModel): a rendered clip of known alpha is measured to within 0.03.
// This isolates flow + method from the blur classifier, whose weights are
// trained separately (tests/test_cli_estimate.cpp runs the real blur net).
#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "estimator/method/method.h"
#include "estimator/synth/oracle.h"
#include "estimator/synth/synth.h"
#include "models/interfaces.h"
#include "tests/test_env.h"

using namespace ss;
using namespace ss::est;


TEST(EstimatorEndToEnd, RaftSmallWithExactBlurMeasuresKnownAlpha) {
  std::string why;
  const std::string raft = test::official_raft_small_h5(&why);
  if (raft.empty()) GTEST_SKIP() << why;
  auto flow_model = models::load_flow_model(raft);
  for (double alpha : {0.12, 0.24}) {
    SynthSpec s;
    s.width = 256;
    s.height = 192;
    s.frames = 5;
    s.alpha = alpha;
    // |K| must exceed 1 px: at alpha = 0.12 that needs more than 8.3 px of motion.
    s.pan_x = 13;
    s.pan_y = 4;
    s.seed = 21;
    SynthObject o;
    o.x0 = 80;
    o.y0 = 90;
    o.vx = -11;
    o.vy = 3;
    o.radius = 30;
    o.tex_x = 60;
    o.tex_y = 40;
    s.objects.push_back(o);
    const SynthRenderer r(s, procedural_texture(320, 240, 21));
    nlohmann::json truth;
    const auto frames = r.render_clip(&truth);
    TruthBlurModel blur(truth, PairSelection{});
    std::vector<FrameRecord> recs;
    for (size_t i = 0; i + 1 < frames.size(); ++i) {
      const nn::Tensor f = flow_model->flow(frames[i], frames[i + 1]);  // (2,H,W)
      const nn::Tensor k = blur.blur(frames[i]).blur;                    // (2,H,W)
      recs.push_back(estimate_frame(f, k, MethodParams{}, int(i)));
    }
    const Aggregate a = aggregate(recs);
    ASSERT_TRUE(a.alpha.has_value());
    EXPECT_EQ(a.frames_used, 4);
    EXPECT_NEAR(*a.alpha, alpha, 0.01) << "alpha " << alpha;  // measured: within 0.001
    EXPECT_LE(a.interval.lo, *a.alpha);
    EXPECT_GE(a.interval.hi, *a.alpha);
    std::printf("alpha %.3f: estimated %.4f (interval %.4f-%.4f)\n", alpha, *a.alpha, a.interval.lo, a.interval.hi);
  }
}

// A tampered clip's frames (dropped, duplicated, blended) each get the blur
// of the scene at their nominal opening time: for a pure pan that is the
// rendered alpha times the pan, whatever was done to the frame order.
TEST(EstimatorEndToEnd, TruthBlurOfTamperedFramesIsTheRenderedExposure) {
  SynthSpec s;
  s.width = 32;
  s.height = 24;
  s.frames = 6;
  s.alpha = 0.3;
  s.pan_x = 4;
  s.pan_y = -2;
  s.drop = 2;
  s.duplicate = 3;
  s.interp_factor = 2;
  s.interp_from = 1;
  s.interp_to = 3;
  const SynthRenderer r(s, procedural_texture(32, 24, 1));
  nlohmann::json truth;
  const auto frames = r.render_clip(&truth);
  ASSERT_EQ(frames.size(), 6u + 2 + 2);  // 2 duplicates, 2 blends
  TruthBlurModel blur(truth, PairSelection{});
  for (size_t j = 0; j < frames.size(); ++j) {
    const nn::Tensor k = blur.blur(frames[j]).blur;  // (2,24,32)
    EXPECT_NEAR(k.at(0, 12, 16), 0.3 * 4, 1e-4) << "frame " << j << " " << truth["frames"][j]["kind"];
    EXPECT_NEAR(k.at(1, 12, 16), 0.3 * -2, 1e-4) << "frame " << j;
  }
  // Past the last frame of the truth: an error, not a guess.
  EXPECT_THROW(blur.blur(frames[0]), Error);
}
