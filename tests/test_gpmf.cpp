// The camera's recorded exposure (estimator/input/gpmf.h): GPMF KLV payloads
// and MP4 box trees built byte by byte here, a clip whose gpmd track ffmpeg
// writes, and `estimate --json` on it. Every expected value is planted.
#include "tests/video_support.h"
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "estimator/input/gpmf.h"
#include "estimator/report/report.h"
#include "tests/test_env.h"

using namespace ss;
using namespace ss::est;
namespace fs = std::filesystem;

namespace {

std::string be(uint64_t v, int bytes) {
  std::string s;
  for (int i = bytes - 1; i >= 0; --i) s += char((v >> (8 * i)) & 0xff);
  return s;
}

std::string f32(float v) {
  uint32_t u;
  std::memcpy(&u, &v, 4);
  return be(u, 4);
}

// One KLV item, padded to 4 bytes.
std::string klv(const std::string& key, char type, int struct_size, int repeat, const std::string& data) {
  std::string s = key + std::string(1, type) + char(struct_size) + be(uint64_t(repeat), 2) + data;
  s.resize((s.size() + 3) / 4 * 4, '\0');
  return s;
}
std::string nest(const std::string& key, const std::string& body) { return klv(key, '\0', 1, int(body.size()), body); }

std::string floats(const std::vector<float>& v) {
  std::string s;
  for (float x : v) s += f32(x);
  return s;
}

// A SHUT stream as GoPro writes it: name, unit, one float per frame.
std::string shut_stream(const std::vector<float>& v) {
  return nest("STRM", klv("STNM", 'c', 1, 23, "Exposure time (shutter)") + klv("SIUN", 'c', 1, 1, "s") +
                          klv("SHUT", 'f', 4, int(v.size()), floats(v)));
}

// An accelerometer stream beside it: 3 int16 per sample, with its own SCAL.
std::string accl_stream() {
  std::string xyz;
  for (int i = 0; i < 6; ++i) xyz += be(uint64_t(1000 + i), 2);
  return nest("STRM", klv("SCAL", 's', 2, 1, be(418, 2)) + klv("ACCL", 's', 6, 2, xyz));
}

std::vector<double> shut_of(const std::string& payload) {
  const std::vector<uint8_t> b(payload.begin(), payload.end());  // exactly the payload: no slack to over-read into
  return gpmf_shutter_values(b.data(), b.size());
}

ErrorKind kind_of(const std::function<void()>& f, std::string* msg = nullptr) {
  try {
    f();
  } catch (const Error& e) {
    if (msg) *msg = e.what();
    return e.kind();
  }
  return ErrorKind::Internal;
}

std::vector<double> as_double(const std::vector<float>& v) { return std::vector<double>(v.begin(), v.end()); }

}  // namespace

TEST(GpmfKlv, ShutFromNestedDevcAndStrmBesideOtherStreams) {
  const std::vector<float> planted = {1 / 205.f, 1 / 240.f, 0.0031f, 0.00078f, 0.0101f};
  const std::string devc = nest("DEVC", klv("DVID", 'L', 4, 1, be(1, 4)) + klv("DVNM", 'c', 1, 11, "HERO5 Black") +
                                            accl_stream() + shut_stream(planted) + accl_stream());
  EXPECT_EQ(shut_of(devc), as_double(planted));
  // Two devices (a camera on a drone), each with a SHUT: both, in order.
  const std::vector<float> second = {0.002f, 0.004f};
  EXPECT_EQ(shut_of(devc + nest("DEVC", shut_stream(second))),
            as_double({1 / 205.f, 1 / 240.f, 0.0031f, 0.00078f, 0.0101f, 0.002f, 0.004f}));
  // Zero bytes after the last item are GPMF's padding; a zero key ends the
  // payload, whatever follows it.
  EXPECT_EQ(shut_of(devc + std::string(12, '\0')), as_double(planted));
  EXPECT_EQ(shut_of(devc + std::string(8, '\0') + klv("SHUT", 'f', 4, 1, f32(-1))), as_double(planted));
  EXPECT_TRUE(shut_of(nest("DEVC", accl_stream())).empty());
  EXPECT_TRUE(shut_of(std::string(64, '\0')).empty());
  EXPECT_TRUE(shut_of("").empty());
}

TEST(GpmfKlv, PaddingAndRepeatCountsSetEachItemsLength) {
  // Struct size 3 x repeat 3 = 9 bytes (padded to 12), 1 x 5 (to 8), 2 x 1 (to 4),
  // before SHUT in the same stream: a reader that ignores either count or the
  // padding lands inside them and reads garbage or fails.
  const std::string odd = klv("ODD3", 'B', 3, 3, "abcdefghi") + klv("NAME", 'c', 1, 5, "hello") +
                          klv("TWO2", 'S', 2, 1, be(7, 2));
  ASSERT_EQ(odd.size(), 8 + 12 + 8 + 8 + 8 + 4u);
  const std::vector<float> v = {0.001f, 0.002f, 0.003f};
  EXPECT_EQ(shut_of(nest("DEVC", nest("STRM", odd + klv("SHUT", 'f', 4, 3, floats(v))))), as_double(v));
  // A struct of 4 bytes repeated 3 times, and 12 bytes repeated once, are both 12 bytes of floats:
  // one value per frame needs the former.
  std::string msg;
  EXPECT_EQ(kind_of([&] { shut_of(nest("STRM", klv("SHUT", 'f', 12, 1, floats(v)))); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find("not one number per frame"), std::string::npos) << msg;
}

TEST(GpmfKlv, ScalDividesAndStaysInItsOwnStream) {
  // SHUT as uint16 ticks of 1/48000 s.
  const std::string ticks = be(240, 2) + be(96, 2) + be(48, 2);
  EXPECT_EQ(shut_of(nest("DEVC", nest("STRM", klv("SCAL", 'l', 4, 1, be(48000, 4)) + klv("SHUT", 'S', 2, 3, ticks)))),
            (std::vector<double>{240 / 48000.0, 96 / 48000.0, 48 / 48000.0}));
  // The ACCL stream's SCAL (418) before it does not scale the SHUT stream's floats.
  const std::vector<float> v = {0.004f};
  EXPECT_EQ(shut_of(nest("DEVC", accl_stream() + shut_stream(v))), as_double(v));
  // A float SCAL, and a Q15.16 SHUT: 0.5 s / 100.
  EXPECT_EQ(shut_of(nest("STRM", klv("SCAL", 'f', 4, 1, f32(100)) + klv("SHUT", 'q', 4, 1, be(0x8000, 4)))),
            (std::vector<double>{0.005}));
  std::string msg;
  EXPECT_EQ(kind_of([&] { shut_of(nest("STRM", klv("SCAL", 'l', 4, 1, be(0, 4)) + klv("SHUT", 'f', 4, 1, f32(1)))); },
                    &msg),
            ErrorKind::BadInput);
  EXPECT_NE(msg.find("SCAL"), std::string::npos) << msg;
  EXPECT_EQ(kind_of([&] {
              shut_of(nest("STRM", klv("SCAL", 'l', 4, 2, be(1, 4) + be(2, 4)) + klv("SHUT", 'f', 4, 1, f32(1))));
            }),
            ErrorKind::BadInput);
}

TEST(GpmfKlv, ComplexStructShutIsLaidOutByType) {
  EXPECT_EQ(shut_of(nest("STRM", klv("TYPE", 'c', 1, 1, "f") + klv("SHUT", '?', 4, 2, floats({0.25f, 0.125f})))),
            (std::vector<double>{0.25, 0.125}));
  // Two elements per struct is not one exposure per frame; no TYPE at all says nothing.
  const std::string two = klv("TYPE", 'c', 1, 2, "ff") + klv("SHUT", '?', 8, 1, floats({1, 2}));
  EXPECT_EQ(kind_of([&] { shut_of(nest("STRM", two)); }),
            ErrorKind::BadInput);
  EXPECT_EQ(kind_of([&] { shut_of(nest("STRM", klv("SHUT", '?', 4, 1, floats({1})))); }), ErrorKind::BadInput);
}

TEST(GpmfKlv, ValuesThatAreNoExposureAreRejected) {
  for (float v : {0.f, -0.004f, std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    std::string msg;
    EXPECT_EQ(kind_of([&] { shut_of(nest("STRM", klv("SHUT", 'f', 4, 1, f32(v)))); }, &msg), ErrorKind::BadInput) << v;
    EXPECT_NE(msg.find("not an exposure"), std::string::npos) << msg;
  }
  // A string is not a number.
  EXPECT_EQ(kind_of([&] { shut_of(nest("STRM", klv("SHUT", 'c', 1, 4, "fast"))); }), ErrorKind::BadInput);
}

TEST(GpmfKlv, TruncatedOrOversizedLengthsAreRejectedWithoutOverRead) {
  const std::string good = nest("DEVC", accl_stream() + shut_stream({0.001f, 0.002f}));
  ASSERT_EQ(shut_of(good).size(), 2u);
  // Every cut inside the DEVC leaves it claiming more than the buffer holds.
  for (size_t n = 1; n < good.size(); ++n) {
    std::string msg;
    EXPECT_EQ(kind_of([&] { shut_of(good.substr(0, n)); }, &msg), ErrorKind::BadInput) << "cut at " << n;
  }
  // A SHUT whose repeat count runs past its STRM, a STRM past its DEVC.
  std::string big = good;
  const size_t shut_at = big.find("SHUT");
  big[shut_at + 6] = char(0x40);  // repeat 0x4002
  std::string msg;
  EXPECT_EQ(kind_of([&] { shut_of(big); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find("'SHUT'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("claims"), std::string::npos) << msg;
  std::string strm = good;
  strm[good.find("STRM", 8) + 7] = char(0xff);
  EXPECT_EQ(kind_of([&] { shut_of(strm); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find("'STRM'"), std::string::npos) << msg;
}

TEST(GpmfKlv, DeepNestingIsRejected) {
  std::string s = shut_stream({0.01f});
  for (int i = 0; i < 7; ++i) s = nest("DEVC", s);
  EXPECT_EQ(shut_of(s).size(), 1u);  // 8 levels: read
  for (int i = 0; i < 20; ++i) s = nest("DEVC", s);
  std::string msg;
  EXPECT_EQ(kind_of([&] { shut_of(s); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find("nested deeper"), std::string::npos) << msg;
}

// ---- MP4 box trees built by hand ----

namespace {

std::string box(const std::string& type, const std::string& body) { return be(8 + body.size(), 4) + type + body; }
std::string box64(const std::string& type, const std::string& body) {
  return be(1, 4) + type + be(16 + body.size(), 8) + body;
}
std::string full(const std::string& type, const std::string& body) { return box(type, std::string(4, '\0') + body); }

struct Layout {
  bool large_sizes = false;  // moov, trak and mdat with 64-bit sizes
  bool co64 = false, stz2 = false;
  bool empty_boxes = false;  // 8-byte 'free' boxes between the others
  bool mdat_last_size0 = false;  // ftyp, moov, mdat of size 0 ("to the end of the file")
  std::string format = "gpmd";
};

// Three GPMF samples in two chunks (2 + 1, with 4 bytes between them),
// timescale 1000, 1001 ticks each.
std::string hand_mp4(const std::vector<std::string>& s, const Layout& o) {
  auto b = [&](const std::string& t, const std::string& body) { return o.large_sizes ? box64(t, body) : box(t, body); };
  const std::string e = o.empty_boxes ? box("free", "") : "";
  const std::string ftyp = box("ftyp", "isom" + be(0x200, 4) + "isommp41");
  const std::string mdat_body = s[0] + s[1] + "GAP!" + s[2];
  auto moov_for = [&](uint64_t mdat_body_at) {
    const uint64_t c1 = mdat_body_at, c2 = c1 + s[0].size() + s[1].size() + 4;
    std::string sizes;
    for (const auto& x : s) sizes += o.stz2 ? be(x.size(), 2) : be(x.size(), 4);
    const std::string stsz =
        o.stz2 ? full("stz2", be(16, 4) + be(3, 4) + sizes) : full("stsz", be(0, 4) + be(3, 4) + sizes);
    const std::string stco = o.co64 ? full("co64", be(2, 4) + be(c1, 8) + be(c2, 8))
                                    : full("stco", be(2, 4) + be(c1, 4) + be(c2, 4));
    const std::string stbl =
        box("stbl", full("stsd", be(1, 4) + box(o.format, std::string(6, '\0') + be(1, 2) + be(0, 4))) + e +
                        full("stts", be(1, 4) + be(3, 4) + be(1001, 4)) +
                        full("stsc", be(2, 4) + be(1, 4) + be(2, 4) + be(1, 4) + be(2, 4) + be(1, 4) + be(1, 4)) +
                        stsz + e + stco);
    const std::string hdlr = full("hdlr", be(0, 4) + "meta" + std::string(12, '\0') + "GoPro MET" + '\0');
    const std::string mdia =
        box("mdia", full("mdhd", be(0, 4) + be(0, 4) + be(1000, 4) + be(3003, 4) + be(0, 4)) + hdlr + e +
                        box("minf", e + stbl));
    // In the 64-bit layout a box before the trak ends in 0xff bytes: a walker
    // that steps over a 16-byte header as if it were 8 lands on them.
    const std::string udta = o.large_sizes ? box64("udta", std::string(8, '\xff')) : "";
    return b("moov", e + udta + b("trak", box("tkhd", std::string(84, '\0')) + mdia) + e);
  };
  if (o.mdat_last_size0) {
    const size_t moov_size = moov_for(0).size();
    return ftyp + e + moov_for(ftyp.size() + e.size() + moov_size + 8) + be(0, 4) + "mdat" + mdat_body;
  }
  const std::string mdat = b("mdat", mdat_body);
  const size_t header = o.large_sizes ? 16 : 8;
  return ftyp + e + mdat + e + moov_for(ftyp.size() + e.size() + header);
}

std::vector<std::string> three_samples() {
  return {nest("DEVC", shut_stream({0.010f, 0.011f})), nest("DEVC", accl_stream() + shut_stream({0.012f})),
          nest("DEVC", shut_stream({0.013f, 0.014f, 0.015f}))};
}

std::string write_file(const std::string& dir, const std::string& name, const std::string& bytes) {
  const std::string p = dir + "/" + name;
  std::ofstream(p, std::ios::binary) << bytes;
  return p;
}

bool records(const std::string& path) { return read_recorded_exposure(path).has_value(); }

void expect_three_samples(const std::string& path) {
  const auto samples = read_gpmf_track(path);
  ASSERT_TRUE(samples.has_value()) << path;
  ASSERT_EQ(samples->size(), 3u);
  const auto planted = three_samples();
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(std::string((*samples)[i].payload.begin(), (*samples)[i].payload.end()), planted[i]) << i;
    EXPECT_DOUBLE_EQ((*samples)[i].time_s, 1.001 * double(i));
    EXPECT_DOUBLE_EQ((*samples)[i].duration_s, 1.001);
  }
  const auto frames = read_recorded_exposure(path);
  ASSERT_TRUE(frames.has_value());
  ASSERT_EQ(frames->size(), 6u);
  const std::vector<float> e = {0.010f, 0.011f, 0.012f, 0.013f, 0.014f, 0.015f};
  const std::vector<int64_t> sample = {0, 0, 1, 2, 2, 2};
  const std::vector<double> t = {0, 0.5005, 1.001, 2.002, 2.002 + 1.001 / 3, 2.002 + 2 * 1.001 / 3};
  for (size_t i = 0; i < 6; ++i) {
    EXPECT_EQ((*frames)[i].exposure_s, double(e[i])) << i;
    EXPECT_EQ((*frames)[i].sample, sample[i]) << i;
    EXPECT_NEAR((*frames)[i].time_s, t[i], 1e-12) << i;
  }
}

}  // namespace

TEST(GpmfMp4, HandBuiltTrackGivesEverySampleAndFrame) {
  const std::string d = test::scratch_dir("gpmf");
  expect_three_samples(write_file(d, "plain.mp4", hand_mp4(three_samples(), {})));
}

TEST(GpmfMp4, SixtyFourBitSizesCo64AndStz2) {
  const std::string d = test::scratch_dir("gpmf");
  Layout o;
  o.large_sizes = o.co64 = o.stz2 = true;
  const std::string bytes = hand_mp4(three_samples(), o);
  ASSERT_EQ(bytes.compare(24 + 4, 4, "mdat"), 0);
  ASSERT_EQ(be(1, 4), bytes.substr(24, 4)) << "the mdat is meant to carry a 64-bit size";
  expect_three_samples(write_file(d, "large.mp4", bytes));
}

TEST(GpmfMp4, EmptyBoxesAndSizeZeroToTheEnd) {
  const std::string d = test::scratch_dir("gpmf");
  Layout o;
  o.empty_boxes = o.mdat_last_size0 = true;
  expect_three_samples(write_file(d, "empty_boxes.mp4", hand_mp4(three_samples(), o)));
}

TEST(GpmfMp4, FilesThatRecordNothingAreNulloptNotErrors) {
  const std::string d = test::scratch_dir("gpmf");
  Layout o;
  o.format = "mp4v";
  EXPECT_FALSE(records(write_file(d, "no_gpmf.mp4", hand_mp4(three_samples(), o))));
  // A GPMF track without SHUT.
  const std::vector<std::string> accl(3, nest("DEVC", accl_stream()));
  EXPECT_TRUE(read_gpmf_track(write_file(d, "accl.mp4", hand_mp4(accl, {}))).has_value());
  EXPECT_FALSE(records(d + "/accl.mp4"));
  // Other formats, a folder, nothing at all.
  EXPECT_FALSE(records(write_file(d, "x.avi", "RIFF" + be(1000, 4) + "AVI LIST" + std::string(64, 'x'))));
  EXPECT_FALSE(records(write_file(d, "x.png", "\x89PNG\r\n\x1a\n" + std::string(64, '\0'))));
  EXPECT_FALSE(records(write_file(d, "empty.mp4", "")));
  EXPECT_FALSE(records(write_file(d, "short.mp4", "ftyp")));
  EXPECT_FALSE(records(d));
  EXPECT_FALSE(records(d + "/missing.mp4"));
}

TEST(GpmfMp4, CorruptBoxesAreBadInputAtEveryCut) {
  const std::string d = test::scratch_dir("gpmf");
  const std::string good = hand_mp4(three_samples(), {});
  // Cut anywhere: a box that runs past the file (BadInput), or, at a box
  // boundary before the moov, no moov (nothing recorded); never a value.
  int nothing = 0;
  for (size_t n = 0; n < good.size(); ++n) {
    const std::string p = write_file(d, "cut.mp4", good.substr(0, n));
    std::optional<std::vector<RecordedFrame>> r;
    const ErrorKind k = kind_of([&] { r = read_recorded_exposure(p); });
    if (k == ErrorKind::Internal) {
      EXPECT_FALSE(r.has_value()) << "cut at " << n;
      ++nothing;
    } else {
      EXPECT_EQ(k, ErrorKind::BadInput) << "cut at " << n;
    }
  }
  // Cuts that leave under 8 bytes (no box header) after 0, after the ftyp
  // or after the mdat: no moov.
  EXPECT_EQ(nothing, 3 * 8);
}

TEST(GpmfMp4, TablesThatDoNotFitTheFileAreBadInput) {
  const std::string d = test::scratch_dir("gpmf");
  const std::string good = hand_mp4(three_samples(), {});
  auto patched = [&](const std::string& what, long after, const std::string& bytes) {
    std::string s = good;
    const size_t at = s.find(what);
    EXPECT_NE(at, std::string::npos) << what;
    s.replace(size_t(long(at) + after), bytes.size(), bytes);
    return write_file(d, "patched.mp4", s);
  };
  std::string msg;
  // The first chunk at byte 2^31: outside the file.
  EXPECT_EQ(kind_of([&] { read_gpmf_track(patched("stco", 12, be(0x80000000u, 4))); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find("outside the file"), std::string::npos) << msg;
  // stsz says 4 samples: the chunks hold 3.
  EXPECT_EQ(kind_of([&] { read_gpmf_track(patched("stsz", 12, be(4, 4))); }, &msg), ErrorKind::BadInput);
  // A stts entry count beyond its box.
  EXPECT_EQ(kind_of([&] { read_gpmf_track(patched("stts", 8, be(1000, 4))); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find("stts"), std::string::npos) << msg;
  // stts timing 2 of the 3 samples.
  EXPECT_EQ(kind_of([&] { read_gpmf_track(patched("stts", 12, be(2, 4))); }, &msg), ErrorKind::BadInput);
  // A fixed sample size of 4 G entries with no table behind it.
  EXPECT_EQ(kind_of([&] { read_gpmf_track(patched("stsz", 8, be(16, 4) + be(0xffffffffu, 4))); }, &msg),
            ErrorKind::BadInput);
  // A 64-bit size whose high word is set: 4 GB more than the file.
  {
    Layout o;
    o.large_sizes = true;
    std::string s = hand_mp4(three_samples(), o);
    s[24 + 11] = 1;  // the mdat's 64-bit size, bit 32
    EXPECT_EQ(kind_of([&] { read_gpmf_track(write_file(d, "huge.mp4", s)); }, &msg), ErrorKind::BadInput);
    EXPECT_NE(msg.find("'mdat'"), std::string::npos) << msg;
  }
  // The trak claiming more than the moov holds.
  EXPECT_EQ(kind_of([&] { read_gpmf_track(patched("trak", -4, be(0x7fffffff, 4))); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find("'trak'"), std::string::npos) << msg;
}

// What estimate prints and writes of it (report::camera_record): the
// summary, or why the record could not be read; nothing without one.
TEST(GpmfReport, CameraRecordSummaryUnreadableOrNone) {
  const std::string d = test::scratch_dir("gpmf");
  const std::string good = write_file(d, "good.mp4", hand_mp4(three_samples(), {}));
  const auto c = report::camera_record(good, 30.0);
  ASSERT_TRUE(c.has_value() && c->summary.has_value());
  EXPECT_EQ(report::camera_record_text(c),
            "camera recorded exposure   1/80 s (12.50 ms median, 10.00 - 15.00 ms, 6 frames), alpha 0.3750 "
            "(GPMF SHUT)\n");
  const nlohmann::json j = report::camera_record_json(*c);
  EXPECT_EQ(j["exposure_s"].get<double>(), (double(0.012f) + double(0.013f)) / 2);
  EXPECT_EQ(j["exposure_min_s"].get<double>(), double(0.010f));
  EXPECT_EQ(j["exposure_max_s"].get<double>(), double(0.015f));
  EXPECT_EQ(j["frames"], 6);
  EXPECT_EQ(j["source"], "GPMF SHUT");
  const auto no_fps = report::camera_record(good, std::nullopt);
  EXPECT_TRUE(report::camera_record_json(*no_fps)["alpha"].is_null());
  EXPECT_NE(report::camera_record_text(no_fps).find("alpha unknown (no frame rate)"), std::string::npos);

  const std::string bytes = hand_mp4(three_samples(), {});
  const std::string cut = write_file(d, "cut.mp4", bytes.substr(0, bytes.size() - 10));
  const auto u = report::camera_record(cut, 30.0);
  ASSERT_TRUE(u.has_value());
  EXPECT_FALSE(u->summary.has_value());
  EXPECT_NE(u->unreadable.find("'moov'"), std::string::npos) << u->unreadable;
  EXPECT_EQ(report::camera_record_text(u).rfind("camera recorded exposure   unreadable: " + cut + ": ", 0), 0u)
      << report::camera_record_text(u);
  EXPECT_EQ(report::camera_record_json(*u)["error"], u->unreadable);

  EXPECT_FALSE(report::camera_record(d, 30.0).has_value());
  EXPECT_EQ(report::camera_record_text(std::nullopt), "");
}

// ---- a clip ffmpeg writes, and estimate on it ----

namespace {

bool have_ffmpeg() { return test::run_command("ffmpeg -version >/dev/null 2>&1") == 0; }

// 60 frames at 30 fps; sample k (k = 0, 1) exposes frame i of its second
// for 0.004 - 0.003 k + 0.0001 i s.
std::vector<float> planted_exposure(int sample) {
  std::vector<float> v;
  for (int i = 0; i < 30; ++i) v.push_back(float(0.004 - 0.003 * sample + 0.0001 * i));
  return v;
}

std::string plain_clip(const std::string& dir) {
  const std::string v = dir + "/plain.mp4";
  const std::string cmd = "ffmpeg -loglevel error -y -f lavfi -i testsrc=size=128x96:rate=30:duration=2"
                          " -c:v libx264 -preset ultrafast -bf 0 -pix_fmt yuv420p " + v;
  EXPECT_EQ(test::run_command(cmd), 0) << cmd;
  return v;
}

// The plain clip with a gpmd track of two 1 s samples. As in test_video.cpp
// (GoProLikeLayoutGivesEveryFrame): the data track goes through a MOV, since
// the MP4 muxer takes no data stream from raw input; equal-sized samples let
// the raw demuxer cut the file into them.
std::string gpmf_clip(const std::string& dir) {
  const std::string v = plain_clip(dir);
  const std::string s0 = nest("DEVC", shut_stream(planted_exposure(0)));
  const std::string s1 = nest("DEVC", shut_stream(planted_exposure(1)));
  EXPECT_EQ(s0.size(), s1.size());
  std::ofstream(dir + "/gpmf.bin", std::ios::binary) << s0 + s1;
  const std::string mov = dir + "/gpmf.mov", mp4 = dir + "/gpmf.mp4";
  const std::string a = "ffmpeg -loglevel error -y -i " + v + " -f data -raw_packet_size " + std::to_string(s0.size()) +
                        " -i " + dir + "/gpmf.bin -map 0:v -map 1:0 -c:v copy -c:d copy"
                        " -bsf:d \"setts=ts=N*250:duration=250:time_base=1/250\" -tag:d gpmd -f mov " + mov;
  EXPECT_EQ(test::run_command(a), 0) << a;
  const std::string b = "ffmpeg -loglevel error -y -i " + mov + " -map 0:0 -map 0:1 -c copy " + mp4;
  EXPECT_EQ(test::run_command(b), 0) << b;
  return mp4;
}

// The planted exposures' median, min and max, from their float32 values.
struct Planted {
  double median = (double(planted_exposure(1)[29]) + double(planted_exposure(0)[0])) / 2;
  double min = planted_exposure(1)[0], max = planted_exposure(0)[29];
};

}  // namespace

TEST(GpmfVideo, FfmpegClipGivesThePlantedExposureOfEveryFrame) {
  if (!have_ffmpeg()) GTEST_SKIP() << "ffmpeg not installed (scripts/setup.sh installs it)";
  const std::string d = test::scratch_dir("gpmf");
  const std::string mp4 = gpmf_clip(d);
  const auto frames = read_recorded_exposure(mp4);
  ASSERT_TRUE(frames.has_value());
  ASSERT_EQ(frames->size(), 60u);
  for (int k = 0; k < 2; ++k)
    for (int i = 0; i < 30; ++i) {
      const RecordedFrame& f = (*frames)[size_t(30 * k + i)];
      EXPECT_EQ(f.exposure_s, double(planted_exposure(k)[size_t(i)])) << k << " " << i;
      EXPECT_EQ(f.sample, k);
      EXPECT_NEAR(f.time_s, k + i / 30.0, 1e-9);
    }
  const ExposureSummary s = summarise_exposure(*frames, 30.0);
  const Planted p;
  EXPECT_EQ(s.median_s, p.median);
  EXPECT_EQ(s.min_s, p.min);
  EXPECT_EQ(s.max_s, p.max);
  EXPECT_EQ(s.frames, 60);
  ASSERT_TRUE(s.alpha.has_value());
  EXPECT_DOUBLE_EQ(*s.alpha, p.median * 30);
  EXPECT_FALSE(records(d + "/plain.mp4"));
}

TEST(GpmfCli, EstimateReportsTheCameraRecordOnlyWhenTheFileCarriesIt) {
  SS_REQUIRE_VIDEO();
  if (!have_ffmpeg()) GTEST_SKIP() << "ffmpeg not installed (scripts/setup.sh installs it)";
  const std::string d = test::scratch_dir("gpmf");
  const std::string mp4 = gpmf_clip(d);
  // Seeded random weights: whatever verdict they give, the record is beside it.
  const std::string nets = " --weights " + test::fixture_dir() + "/raft_small_random_weights.h5 --blur-weights " +
                           test::fixture_dir() + "/blurnet_random_weights.h5 --max-frames 2 --quiet --json ";
  const test::CliRun r = test::run_cli("estimate " + mp4 + nets + d + "/gpmf.json", d);
  ASSERT_TRUE(r.rc == 0 || r.rc == exit_code(ErrorKind::NoEstimate) || r.rc == exit_code(ErrorKind::Inconsistent))
      << r.rc << " " << r.err;
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(d + "/gpmf.json"));
  ASSERT_TRUE(j.contains("camera_recorded")) << j.dump();
  const nlohmann::json& c = j["camera_recorded"];
  const Planted p;
  EXPECT_EQ(c["exposure_s"].get<double>(), p.median);
  EXPECT_EQ(c["exposure_min_s"].get<double>(), p.min);
  EXPECT_EQ(c["exposure_max_s"].get<double>(), p.max);
  EXPECT_EQ(c["frames"], 60);
  EXPECT_NEAR(c["alpha"].get<double>(), p.median * 30, 1e-12);
  EXPECT_EQ(c["source"], "GPMF SHUT");
  EXPECT_NE(r.out.find("camera recorded exposure   1/253 s (3.95 ms median, 1.00 - 6.90 ms, 60 frames), alpha 0.1185 "
                       "(GPMF SHUT)\n"),
            std::string::npos)
      << r.out;

  const test::CliRun plain = test::run_cli("estimate " + d + "/plain.mp4" + nets + d + "/plain.json", d);
  ASSERT_EQ(plain.rc, r.rc) << plain.err;
  const nlohmann::json q = nlohmann::json::parse(std::ifstream(d + "/plain.json"));
  EXPECT_FALSE(q.contains("camera_recorded")) << q.dump();
  EXPECT_EQ(plain.out.find("camera recorded"), std::string::npos) << plain.out;
}
