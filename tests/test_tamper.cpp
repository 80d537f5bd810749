// The forensic segmentation (estimator/method/tamper.h) on planted alpha tracks:
// known segments, known factors, seeded noise and outliers; and the false
// alarm rate on untampered tracks.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "core/error.h"
#include "estimator/method/tamper.h"
#include "test_env.h"

namespace {

using namespace ss::est;
namespace fs = std::filesystem;

// A track of n pairs at alpha, each multiplied by exp(N(0, noise)), with a
// share of outliers (x1.6 or x0.6); `factor` applies over [from, to).
std::vector<TrackPoint> planted(int n, double alpha, double noise, unsigned seed, int from = 0, int to = 0,
                                double factor = 1, double outliers = 0.05) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, noise);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<TrackPoint> t(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    t[size_t(i)].frame = i;
    double a = alpha * std::exp(g(rng)) * (i >= from && i < to ? factor : 1.0);
    const double o = u(rng);
    if (o < outliers / 2) a *= 1.6;
    else if (o < outliers) a *= 0.6;
    t[size_t(i)].alpha = a;
    t[size_t(i)].sd = noise * a;
  }
  return t;
}

double iou(const Segment& s, int from, int to_exclusive) {
  const int lo = std::max(s.first, from), hi = std::min(s.last + 1, to_exclusive);
  const int inter = std::max(0, hi - lo);
  const int uni = (s.last + 1 - s.first) + (to_exclusive - from) - inter;
  return double(inter) / uni;
}

const Segment* flagged(const TamperReport& r) {
  for (const auto& s : r.segments)
    if (s.kind != SegmentKind::Consistent && s.kind != SegmentKind::Undecided) return &s;
  return nullptr;
}

TEST(Tamper, SegmentPointsFindANoiselessStep) {
  std::vector<double> y(30, 0.0);
  for (int i = 12; i < 30; ++i) y[size_t(i)] = 0.7;
  const auto cuts = segment_points(y, 0.03, 5.0, 4);
  ASSERT_EQ(cuts.size(), 1u);
  EXPECT_EQ(cuts[0], 12u);
  EXPECT_TRUE(segment_points(std::vector<double>(30, 0.2), 0.03, 5.0, 4).empty());
}

TEST(Tamper, UntamperedTrackIsOneConsistentSegment) {
  const TamperReport r = analyse_track(planted(60, 0.36, 0.1, 1));
  ASSERT_TRUE(r.decided);
  EXPECT_FALSE(r.suspicious) << r.why;
  ASSERT_EQ(r.segments.size(), 1u);
  EXPECT_EQ(r.segments[0].kind, SegmentKind::Consistent);
  EXPECT_NEAR(*r.reference_alpha, 0.36, 0.03);
  EXPECT_EQ(r.reference_source, "majority segment");
}

// The blur model's bias changes with the texture under it, so a panning
// clip's alpha can drift by a third in 20 pairs (measured on the forensic
// benchmark: 0.20 -> 0.27 at true alpha 0.24). That is no tampering: there
// is no step between neighbouring pairs.
TEST(Tamper, SlowDriftIsNotAChangePointButAStepOfTheSameSizeIs) {
  std::vector<TrackPoint> t = planted(60, 0.2, 0.03, 5, 0, 0, 1, 0);
  for (size_t i = 0; i < t.size(); ++i) *t[i].alpha *= std::exp(0.7 * double(i) / 59);  // x2 over the clip
  const TamperReport r = analyse_track(t);
  EXPECT_FALSE(r.suspicious) << r.why;
  EXPECT_EQ(r.segments.size(), 1u) << r.why;
  // The same total change as one step in the middle is found.
  std::vector<TrackPoint> s = planted(60, 0.2, 0.03, 5, 30, 60, std::exp(0.7), 0);
  const TamperReport rs = analyse_track(s);
  EXPECT_TRUE(rs.suspicious) << rs.why;
  EXPECT_EQ(rs.segments.size(), 2u) << rs.why;
}

TEST(Tamper, MiddleDeletionIsFoundClassifiedAndLocalised) {
  for (int k : {2, 3}) {
    SCOPED_TRACE(k);
    const TamperReport r = analyse_track(planted(70, 0.36, 0.1, 7 + k, 25, 50, 1.0 / k));
    ASSERT_TRUE(r.suspicious) << r.why;
    const Segment* s = flagged(r);
    ASSERT_NE(s, nullptr);
    EXPECT_EQ(s->kind, SegmentKind::Deletion) << s->why;
    EXPECT_EQ(s->factor, k) << s->why;
    EXPECT_GE(iou(*s, 25, 50), 0.7) << s->first << "-" << s->last;
    EXPECT_NEAR(*r.reference_alpha, 0.36, 0.03);
  }
}

// A tampered middle that is shorter than the untampered rest: a split of
// the whole track into two sides sees the untampered median on both sides
// of either boundary (measured on the forensic benchmark: warp2_00, 2x over
// pairs 20-39 of 69, read clean by a global split). Both steps are found.
TEST(Tamper, ShortMiddleSegmentIsFoundFromItsTwoSteps) {
  const TamperReport r = analyse_track(planted(69, 0.34, 0.02, 3, 20, 40, 2.0, 0));
  const Segment* s = flagged(r);
  ASSERT_NE(s, nullptr) << r.why;
  EXPECT_EQ(s->kind, SegmentKind::Interpolation) << s->why;
  EXPECT_EQ(s->first, 20);
  EXPECT_EQ(s->last, 39);
  EXPECT_EQ(segment_points([] {
              std::vector<double> y(69, 0.0);
              for (int i = 20; i < 40; ++i) y[size_t(i)] = 0.69;
              return y;
            }(), 0.03, 5.0, 4, 0.25),
            (std::vector<size_t>{20, 40}));
}

TEST(Tamper, InterpolationRaisesAlphaAndIsNamed) {
  const TamperReport r = analyse_track(planted(60, 0.3, 0.1, 21, 20, 42, 2.0));
  const Segment* s = flagged(r);
  ASSERT_NE(s, nullptr) << r.why;
  EXPECT_EQ(s->kind, SegmentKind::Interpolation) << s->why;
  EXPECT_EQ(s->factor, 2);
  EXPECT_GE(iou(*s, 20, 42), 0.7);
  // Above 1: said to be impossible for a camera.
  const TamperReport hi = analyse_track(planted(60, 0.6, 0.1, 22, 20, 42, 2.0));
  const Segment* h = flagged(hi);
  ASSERT_NE(h, nullptr);
  EXPECT_NE(h->why.find("impossible"), std::string::npos) << h->why;
}

// 4x interpolation of alpha 0.36 is alpha' 1.44: every pixel's blur is
// longer than its motion, the method keeps none, and the pairs have no
// alpha. A run of such pairs is interpolation (impossible for a camera),
// not a gap; single ones are not enough.
TEST(Tamper, PairsWhoseBlurExceedsTheMotionAreInterpolation) {
  auto t = planted(60, 0.36, 0.05, 51);
  for (int i = 20; i < 30; ++i) {
    t[size_t(i)].alpha.reset();
    t[size_t(i)].blur_exceeds_motion = true;
  }
  t[45].alpha.reset();
  t[45].blur_exceeds_motion = true;
  const TamperReport r = analyse_track(t);
  ASSERT_TRUE(r.suspicious) << r.why;
  int flagged_segments = 0;
  for (const auto& s : r.segments) {
    if (s.kind == SegmentKind::Consistent) continue;
    ++flagged_segments;
    EXPECT_EQ(s.kind, SegmentKind::Interpolation) << s.why;
    EXPECT_EQ(s.first, 20);
    EXPECT_EQ(s.last, 29);
    EXPECT_NE(s.why.find("impossible"), std::string::npos) << s.why;
  }
  EXPECT_EQ(flagged_segments, 1);
}

TEST(Tamper, WholeClipDeletionNeedsTheExpectedAlpha) {
  const auto t = planted(40, 0.36, 0.1, 31, 0, 40, 0.5);
  EXPECT_FALSE(analyse_track(t).suspicious);  // its own majority is the whole clip
  const TamperReport r = analyse_track(t, {}, 0.36);
  ASSERT_EQ(r.segments.size(), 1u);
  EXPECT_EQ(r.reference_source, "expected");
  EXPECT_EQ(r.segments[0].kind, SegmentKind::Deletion) << r.segments[0].why;
  EXPECT_EQ(r.segments[0].factor, 2);
}

TEST(Tamper, StillPairsBetweenMovingOnesAreDuplication) {
  auto t = planted(40, 0.36, 0.1, 41);
  for (int i = 18; i < 20; ++i) {
    t[size_t(i)].alpha.reset();
    t[size_t(i)].still = true;
  }
  t[0].still = true;  // a still pair at the very start is the camera at rest, not a duplicate
  t[0].alpha.reset();
  const TamperReport r = analyse_track(t);
  ASSERT_TRUE(r.suspicious);
  int dups = 0;
  for (const auto& s : r.segments)
    if (s.kind == SegmentKind::Duplication) {
      ++dups;
      EXPECT_EQ(s.first, 18);
      EXPECT_EQ(s.last, 19);
    } else {
      EXPECT_EQ(s.kind, SegmentKind::Consistent) << s.why;
    }
  EXPECT_EQ(dups, 1);
}

// Pairs where blur and motion disagree (blended frames read so, docs/RESULTS.md)
// make a segment of their own; a single such pair does not.
TEST(Tamper, RunsOfPairsWhereBlurAndMotionDisagreeAreFlagged) {
  auto t = planted(40, 0.36, 0.1, 71);
  for (int i = 15; i < 22; ++i) {
    t[size_t(i)].alpha.reset();
    t[size_t(i)].disagrees = true;
  }
  t[30].alpha.reset();
  t[30].disagrees = true;
  const TamperReport r = analyse_track(t);
  ASSERT_TRUE(r.suspicious);
  int flagged_runs = 0;
  for (const auto& s : r.segments)
    if (s.kind == SegmentKind::MotionMismatch) {
      ++flagged_runs;
      EXPECT_EQ(s.first, 15);
      EXPECT_EQ(s.last, 21);
      EXPECT_NE(s.why.find("blended"), std::string::npos) << s.why;
    } else {
      EXPECT_EQ(s.kind, SegmentKind::Consistent) << s.why;
    }
  EXPECT_EQ(flagged_runs, 1);
  // A clip where every pair disagrees (a 2x blended clip gives no alpha at
  // all) is suspicious without any reference.
  std::vector<TrackPoint> blended(12);
  for (int i = 0; i < 12; ++i) blended[size_t(i)].frame = i, blended[size_t(i)].disagrees = true;
  const TamperReport b = analyse_track(blended);
  EXPECT_TRUE(b.decided);
  EXPECT_TRUE(b.suspicious);
  ASSERT_EQ(b.segments.size(), 1u);
  EXPECT_EQ(b.segments[0].kind, SegmentKind::MotionMismatch);
  EXPECT_FALSE(b.reference_alpha.has_value());
}

TEST(Tamper, RatioNotNearOneOverKIsUnexplained) {
  const TamperReport r = analyse_track(planted(60, 0.36, 0.05, 51, 20, 45, 0.62, 0));
  const Segment* s = flagged(r);
  ASSERT_NE(s, nullptr) << r.why;
  EXPECT_EQ(s->kind, SegmentKind::Unexplained) << s->why;
}

TEST(Tamper, TooFewEstimatesCannotDecide) {
  auto t = planted(20, 0.36, 0.1, 61);
  for (size_t i = 0; i < t.size(); ++i)
    if (i % 7) t[i].alpha.reset();
  const TamperReport r = analyse_track(t);
  EXPECT_FALSE(r.decided);
  EXPECT_FALSE(r.suspicious);
  EXPECT_NE(r.why.find("cannot decide"), std::string::npos) << r.why;
}

// False alarms on untampered tracks (noise 0.1-0.2 in log, 5% outliers,
// 20-120 pairs): at most 5% flagged, as the issue asks of real clips.
TEST(Tamper, FalseAlarmsOnUntamperedTracksStayUnderFivePercent) {
  int alarms = 0;
  const int runs = 200;
  for (int i = 0; i < runs; ++i) {
    const double noise = 0.1 + 0.1 * (i % 5) / 4.0;
    const int n = 20 + (i * 37) % 101;
    alarms += analyse_track(planted(n, 0.05 + 0.45 * (i % 9) / 8.0, noise, 1000 + unsigned(i))).suspicious;
  }
  std::printf("false alarms: %d of %d untampered tracks\n", alarms, runs);
  EXPECT_LE(alarms, runs / 20) << alarms << " of " << runs;
}

// Tracks with the motion per frame (the second witness, tamper.h step 2
// and 4): per pair a motion f(i) and a blur reading b(i) px with seeded
// noise, alpha = b / f, as `tamper` measures them.
template <class Flow, class Blur>
std::vector<TrackPoint> with_motion(int n, Flow flow, Blur blur, unsigned seed, double noise = 0.03) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, noise);
  std::vector<TrackPoint> t(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    TrackPoint& q = t[size_t(i)];
    q.frame = i;
    q.flow_px = flow(i) * std::exp(g(rng) / 3);  // RAFT's mean flow: a third of the blur reading's noise
    q.blur_px = blur(i) * std::exp(g(rng));
    q.alpha = q.blur_px / q.flow_px;
    q.sd = noise * *q.alpha;
  }
  return t;
}

std::vector<const Segment*> all_flagged(const TamperReport& r) {
  std::vector<const Segment*> v;
  for (const auto& s : r.segments)
    if (s.kind != SegmentKind::Consistent && s.kind != SegmentKind::Undecided) v.push_back(&s);
  return v;
}

// The forensic benchmark's warp2_05 (docs/RESULTS.md, "Forensics"): 2x
// interpolation over pairs 20-39 (the motion halves), at alpha 0.24, where
// the blur model's reading of the untampered end drifts from 2.6 px to
// 7 px and back with the texture. By alpha alone the drift hides the
// interpolation's end and the majority is the tampered segment, so the
// untampered start reads as a deletion; the motion places both ends and
// keeps the drifting end consistent.
TEST(Tamper, TheMotionPlacesAnInterpolationThatTheDriftingBlurHides) {
  const auto flow = [](int i) { return i >= 20 && i < 40 ? 5.4 : 10.8; };
  const auto blur = [](int i) {  // as read there: 2.5-3.1 px, 7 px over pairs 52-59, 3.8 px after
    return i < 52 ? 2.5 + 0.6 * i / 51.0 : i < 60 ? 7.0 : 3.8;
  };
  const std::vector<TrackPoint> t = with_motion(69, flow, blur, 11);
  const TamperReport r = analyse_track(t);
  const std::vector<const Segment*> f = all_flagged(r);
  ASSERT_EQ(f.size(), 1u) << r.why;
  EXPECT_EQ(f[0]->kind, SegmentKind::Interpolation) << f[0]->why;
  EXPECT_EQ(f[0]->factor, 2) << f[0]->why;
  EXPECT_EQ(f[0]->first, 20);
  EXPECT_EQ(f[0]->last, 39);
  EXPECT_NEAR(*r.reference_alpha, 0.24, 0.04);
  // By alpha alone (the earlier method) the same track is misread.
  TamperParams alpha_only;
  alpha_only.use_motion = false;
  const TamperReport a = analyse_track(t, alpha_only);
  const std::vector<const Segment*> fa = all_flagged(a);
  EXPECT_FALSE(fa.size() == 1 && fa[0]->first == 20 && fa[0]->last == 39) << a.why;
}

// A lower alpha at the reference's own motion per frame is the blur
// reading, not a deletion (which multiplies the motion): warp2_03 of the
// benchmark read its untampered first 20 pairs 0.69x the rest.
TEST(Tamper, LowerAlphaAtTheReferencesMotionIsTheBlurReading) {
  const auto flow = [](int i) { return i >= 20 && i < 40 ? 6.25 : 12.5; };
  const auto blur = [](int i) { return i < 20 ? 1.6 : 2.3; };
  const std::vector<TrackPoint> t = with_motion(69, flow, blur, 12);
  const TamperReport r = analyse_track(t);
  const std::vector<const Segment*> f = all_flagged(r);
  ASSERT_EQ(f.size(), 1u) << r.why;
  EXPECT_EQ(f[0]->first, 20);
  EXPECT_EQ(f[0]->last, 39);
  EXPECT_EQ(f[0]->kind, SegmentKind::Interpolation) << f[0]->why;
  bool explained = false;
  for (const auto& s : r.segments)
    explained = explained || s.why.find("the blur reading differs here, not the frame rate") != std::string::npos;
  EXPECT_TRUE(explained) << "the first pairs' lower alpha is not put down to the blur reading";
  // And a real deletion, whose motion doubles, is still a deletion.
  const auto deleted = [](int i) { return i >= 20 && i < 40 ? 25.0 : 12.5; };
  const TamperReport d = analyse_track(with_motion(69, deleted, [](int) { return 2.3; }, 13));
  const std::vector<const Segment*> fd = all_flagged(d);
  ASSERT_EQ(fd.size(), 1u) << d.why;
  EXPECT_EQ(fd[0]->kind, SegmentKind::Deletion) << fd[0]->why;
  EXPECT_EQ(fd[0]->factor, 2);
  EXPECT_EQ(fd[0]->first, 20);
  EXPECT_EQ(fd[0]->last, 39);
}

// A camera that changes speed moves its blur with it: a sharp step of the
// motion that the blur follows is no change point, and the clip is clean.
TEST(Tamper, ACameraThatChangesSpeedIsNotTampering) {
  const auto flow = [](int i) { return i < 30 ? 8.0 : 20.0; };
  const auto blur = [](int i) { return i < 30 ? 2.4 : 6.0; };
  const TamperReport r = analyse_track(with_motion(60, flow, blur, 14));
  EXPECT_FALSE(r.suspicious) << r.why;
  EXPECT_TRUE(all_flagged(r).empty()) << r.why;
}

// 4x interpolation by blending leaves a few estimates among pairs without
// one (blend4_03: 5 estimates in 20 pairs, alpha 4x, motion 1/7). Too few
// for alpha alone; with the motion confirming, each run is interpolation.
TEST(Tamper, FewEstimatesAreEnoughWhereTheMotionConfirms) {
  const auto flow = [](int i) { return i >= 20 && i < 40 ? 1.6 : 11.3; };
  const auto blur = [](int i) { return i >= 20 && i < 40 ? 1.5 : 2.4; };
  std::vector<TrackPoint> t = with_motion(59, flow, blur, 15);
  for (int i = 20; i < 40; ++i)
    if (i != 21 && i != 22 && i != 25 && i != 29 && i != 30) {
      t[size_t(i)].alpha.reset();
      t[size_t(i)].flow_px = t[size_t(i)].blur_px = 0;
    }
  const TamperReport r = analyse_track(t);
  int pairs = 0;
  for (const Segment* s : all_flagged(r)) {
    EXPECT_EQ(s->kind, SegmentKind::Interpolation) << s->why;
    EXPECT_GE(s->first, 20);
    EXPECT_LE(s->last, 39);
    pairs += s->points;
  }
  EXPECT_GE(pairs, 16) << r.why;
  TamperParams alpha_only;
  alpha_only.use_motion = false;
  int pairs_alpha_only = 0;
  for (const Segment* s : all_flagged(analyse_track(t, alpha_only))) pairs_alpha_only += s->points;
  EXPECT_LT(pairs_alpha_only, pairs);
}

// False alarms with the motion: untampered tracks whose blur reading swings
// by up to 2x with the texture (+-0.35 in log) and whose camera changes
// speed, the blur following: at most 5% flagged.
TEST(Tamper, FalseAlarmsWithTheMotionStayUnderFivePercent) {
  int alarms = 0;
  const int runs = 200;
  for (int i = 0; i < runs; ++i) {
    const int n = 30 + (i * 37) % 91;
    const double alpha = 0.1 + 0.4 * (i % 9) / 8.0, speed = 6 + (i % 7) * 2.0, drift = 0.35 * (i % 4) / 3.0;
    const int change = n / 3 + i % 11;
    const double speed_step = i % 3 == 0 ? 1.8 : 1.0;  // a third of the clips change speed
    const auto flow = [&](int j) { return speed * (j >= change ? speed_step : 1.0); };
    const auto blur = [&](int j) {
      return alpha * flow(j) * std::exp(drift * std::sin(6.2832 * j / (25.0 + i % 13)));
    };
    alarms += analyse_track(with_motion(n, flow, blur, 2000 + unsigned(i), 0.05 + 0.05 * (i % 3))).suspicious;
  }
  std::printf("false alarms with the motion: %d of %d untampered tracks\n", alarms, runs);
  EXPECT_LE(alarms, runs / 20) << alarms << " of " << runs;
}

// The same through the command line, from a track file (`tamper --track`,
// the per-pair records an earlier run wrote, with their motion): the
// default uses the motion, `--alpha-only` does not, and the JSON says which.
TEST(TamperTrackCli, TheMotionWitnessAndAlphaOnlyFromATrackFile) {
  const fs::path dir = ss::test::scratch_dir("tamper_track");
  const auto flow = [](int i) { return i >= 20 && i < 40 ? 5.4 : 10.8; };
  const auto blur = [](int i) { return i < 52 ? 2.5 + 0.6 * i / 51.0 : i < 60 ? 7.0 : 3.8; };
  nlohmann::json frames = nlohmann::json::array();
  for (const TrackPoint& q : with_motion(69, flow, blur, 11))
    frames.push_back({{"frame", q.frame}, {"alpha_patch", *q.alpha}, {"alpha_sd", q.sd}, {"still", false},
                      {"mean_flow_px", q.flow_px}, {"mean_blur_px", q.blur_px}});
  const std::string track = (dir / "track.json").string();
  std::ofstream(track) << nlohmann::json{{"frames", frames}, {"fps", 30.0}}.dump();
  for (const bool alpha_only : {false, true}) {
    SCOPED_TRACE(alpha_only ? "--alpha-only" : "default");
    const std::string out = (dir / (alpha_only ? "alpha_only.json" : "default.json")).string();
    const int rc = ss::test::run_command(ss::test::cli_path() + " tamper --track " + track + " --quiet --json " + out +
                                         (alpha_only ? " --alpha-only" : "") + " >/dev/null 2>&1");
    EXPECT_EQ(rc, ss::exit_code(ss::ErrorKind::Suspicious));
    const nlohmann::json j = nlohmann::json::parse(std::ifstream(out));
    EXPECT_EQ(j["tamper_settings"]["motion_witness"], !alpha_only);
    EXPECT_EQ(j["reference_motion_px"].is_null(), alpha_only) << j["reference_motion_px"];
    std::vector<nlohmann::json> flagged;
    for (const auto& sg : j["segments"])
      if (sg["kind"] != "consistent" && sg["kind"] != "undecided") flagged.push_back(sg);
    const bool just_the_interpolation = flagged.size() == 1 && flagged[0]["kind"] == "interpolation" &&
                                        flagged[0]["first_frame"] == 20 && flagged[0]["last_frame"] == 39;
    EXPECT_EQ(just_the_interpolation, !alpha_only) << j["segments"].dump();
  }
}

// The whole chain on generated clips: `synth --delete-factor 2` over output
// pairs 10-19 of 30 (a textured painting, 8.5 px/frame pan, alpha 0.5), and
// the same clip untampered. The first is suspicious (exit 9) with a deletion
// segment k = 2 over the true pairs; the control is clean (exit 0).
class TamperCli : public ::testing::Test {
 protected:
  void SetUp() override {
    raft_ = ss::test::official_raft_small_h5(&why_);
    if (raft_.empty()) GTEST_SKIP() << why_;
    ASSERT_TRUE(ss::test::file_exists(kPhoto)) << kPhoto << " is missing: run scripts/setup.sh";
    dir_ = ss::test::scratch_dir("tamper");
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  std::string synth(const std::string& name, int frames, const std::string& extra) {
    const std::string out = (dir_ / name).string();
    const std::string cmd = ss::test::cli_path() + " synth " + out + " --source " + kPhoto +
                            " --width 160 --height 120 --frames " + std::to_string(frames) +
                            " --fps 15 --alpha 0.5 --pan-x 8 --pan-y 3 --seed 5 --quiet " + extra;
    EXPECT_EQ(ss::test::run_command(cmd), 0) << cmd;
    return out;
  }
  int tamper(const std::string& clip, const std::string& extra, nlohmann::json* j) {
    const std::string js = (dir_ / "t.json").string();
    fs::remove(js);
    const int rc = ss::test::run_command(ss::test::cli_path() + " tamper " + clip + " --weights " + raft_ +
                                         " --quiet --json " + js + " " + extra + " >/dev/null 2>&1");
    if (fs::exists(js)) *j = nlohmann::json::parse(std::ifstream(js));
    return rc;
  }
  static constexpr const char* kPhoto = "/usr/share/doc/opencv-doc/examples/data/starry_night.jpg";
  std::string raft_, why_;
  fs::path dir_;
};

TEST_F(TamperCli, MiddleDeletionIsSuspiciousAndLocalisedControlIsClean) {
  nlohmann::json j;
  const std::string del = synth("del", 30, "--delete-factor 2 --delete-from 10 --delete-to 20");
  const std::string plot = (dir_ / "t.png").string();
  ASSERT_EQ(tamper(del, "--plot " + plot, &j), ss::exit_code(ss::ErrorKind::Suspicious)) << j.dump();
  EXPECT_EQ(j["verdict"], "suspicious");
  EXPECT_TRUE(fs::exists(plot));
  int deletions = 0;
  for (const auto& s : j["segments"]) {
    if (s["kind"] == "consistent") continue;
    ASSERT_EQ(s["kind"], "deletion") << s.dump();
    EXPECT_EQ(s["factor"], 2);
    Segment seg;
    seg.first = s["first_frame"];
    seg.last = s["last_frame"];
    EXPECT_GE(iou(seg, 10, 20), 0.7) << s.dump();
    ++deletions;
  }
  EXPECT_EQ(deletions, 1);
  // The same records analysed again from the JSON (--track): the same
  // segments without measuring; a higher threshold is still one deletion.
  const fs::path measured = dir_ / "measured.json";
  fs::copy_file(dir_ / "t.json", measured);
  nlohmann::json again;
  ASSERT_EQ(tamper("", "--track " + measured.string(), &again), ss::exit_code(ss::ErrorKind::Suspicious));
  EXPECT_EQ(again["segments"], j["segments"]);
  EXPECT_EQ(again["frames"], j["frames"]);
  ASSERT_EQ(tamper("", "--track " + measured.string() + " --threshold 8", &again),
            ss::exit_code(ss::ErrorKind::Suspicious));
  EXPECT_EQ(tamper(del, "--track " + measured.string(), &again), ss::exit_code(ss::ErrorKind::Usage));  // both
  // The control, with a reference twice the truth: the whole clip then reads
  // as a deletion by 2 (Tamper.WholeClipDeletionNeedsTheExpectedAlpha checks
  // the logic on planted tracks; here the clean majority verdict too).
  const std::string ctl = synth("ctl", 30, "");
  EXPECT_EQ(tamper(ctl, "", &j), 0) << j.dump();
  EXPECT_EQ(j["verdict"], "clean");
  ASSERT_EQ(j["segments"].size(), 1u) << j.dump();
  EXPECT_NEAR(j["reference_alpha"].get<double>(), 0.5, 0.1);
}

// 2x interpolation by warping along the project's own RAFT flow (synth
// --interpolate-method warp) over rendered frames 10-14: output pairs 10-19
// read alpha' = 2 alpha, with the blur model and with the exact blur.
TEST_F(TamperCli, MiddleWarpInterpolationIsFoundWithTheModelAndTheOracle) {
  const std::string clip =
      synth("warp", 30, "--interpolate 2 --interpolate-method warp --interpolate-from 10 --interpolate-to 15 --weights " + raft_);
  const nlohmann::json truth = nlohmann::json::parse(std::ifstream(fs::path(clip) / "ground_truth.json"));
  ASSERT_EQ(truth["tampered_segments"].size(), 1u) << truth.dump();
  EXPECT_EQ(truth["tampered_segments"][0]["first"], 10);
  EXPECT_EQ(truth["tampered_segments"][0]["last"], 19);
  for (const char* mode : {"", "--blur-oracle"}) {
    nlohmann::json j;
    ASSERT_EQ(tamper(clip, mode, &j), ss::exit_code(ss::ErrorKind::Suspicious)) << mode << j.dump();
    EXPECT_EQ(j["settings"]["blur_oracle"], std::string(mode).empty() ? false : true);
    int found = 0;
    for (const auto& s : j["segments"]) {
      if (s["kind"] == "consistent") continue;
      ASSERT_EQ(s["kind"], "interpolation") << mode << s.dump();
      EXPECT_EQ(s["factor"], 2) << mode << s.dump();
      Segment seg;
      seg.first = s["first_frame"];
      seg.last = s["last_frame"];
      EXPECT_GE(iou(seg, 10, 20), 0.7) << mode << s.dump();
      ++found;
    }
    EXPECT_EQ(found, 1) << mode << j.dump();
  }
}

TEST_F(TamperCli, BadOptionsAndTooShortClipsSayWhy) {
  nlohmann::json j;
  const std::string ctl = synth("short", 4, "");
  EXPECT_EQ(tamper(ctl, "--expected-alpha 1.5", &j), ss::exit_code(ss::ErrorKind::Usage));
  EXPECT_EQ(tamper(ctl, "--expected-alpha 0.5 --exposure 0.01", &j), ss::exit_code(ss::ErrorKind::Usage));
  EXPECT_EQ(tamper(ctl, "--exposure 0.2 --fps 15", &j), ss::exit_code(ss::ErrorKind::Usage));  // alpha 3 > 1
  EXPECT_EQ(tamper(ctl, "--exposure 0.01", &j), ss::exit_code(ss::ErrorKind::Usage));  // a folder has no fps
  EXPECT_FALSE(fs::exists(dir_ / "t.json"));
  // Three pairs: fewer than --min-points estimates: cannot decide, not "clean".
  EXPECT_EQ(tamper(ctl, "", &j), ss::exit_code(ss::ErrorKind::NoEstimate));
  EXPECT_EQ(j["verdict"], "cannot_decide");
}

}  // namespace
