// Fuzz target: the frame-folder reader (estimator/input/video: FrameSource
// on a folder, list_image_files, PairReader). The input is a small archive of
// files, each "[name byte][size: 2 bytes, little endian][size bytes]"; the
// name byte picks the file's number and extension (so a folder can mix
// formats, hold files that are not images, or miss numbers), and a record cut
// short ends the archive. The files go into a fresh folder that is then read
// as the estimator reads it. It must either deliver frames that all have the
// first frame's size, RGB, in file-name order, or throw Error(BadInput) (or
// InputMissing for an unlistable folder), never crash or throw anything else.
#include <algorithm>
#include <filesystem>

#include "estimator/input/video.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

// Image extensions the reader takes, in both cases, and two it must ignore.
const char* const kExt[] = {".png", ".jpg", ".ppm", ".pgm", ".bmp", ".tif", ".webp", ".jpeg",
                            ".PNG", ".JPG", ".tiff", ".PPM", ".txt", ".flo", ".bmp", ".png"};
constexpr int kMaxFiles = 8;

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fs = std::filesystem;
  const std::string dir = ss::fuzz::scratch() + "/frames";
  fs::remove_all(dir);
  fs::create_directories(dir);
  int images = 0, files = 0;
  size_t at = 0;
  while (files < kMaxFiles && at + 3 <= size) {
    const uint8_t name = data[at];
    const size_t len = size_t(data[at + 1]) | size_t(data[at + 2]) << 8;
    at += 3;
    if (at + len > size) break;
    const char* ext = kExt[name & 15];
    const std::string file = dir + "/frame_" + std::to_string(name >> 4) + ext;
    if (!fs::exists(file)) {
      ++files;
      const std::string e = ext;
      images += e != ".txt" && e != ".flo";
    }
    ss::fuzz::write_bytes(file, data + at, len);
    at += len;
  }
  const std::vector<std::string> listed = ss::est::list_image_files(dir);
  SS_FUZZ_CHECK(int(listed.size()) == images, "listed %zu image files of %d", listed.size(), images);
  SS_FUZZ_CHECK(std::is_sorted(listed.begin(), listed.end()), "listing not in name order");
  try {
    auto src = ss::est::FrameSource::open(dir);
    SS_FUZZ_CHECK(src->announced_frames() == images, "announces %lld of %d", (long long)src->announced_frames(), images);
    SS_FUZZ_CHECK(src->width() > 0 && src->height() > 0, "size %dx%d", src->width(), src->height());
    SS_FUZZ_CHECK(!src->fps(), "a folder has no frame rate");
    ss::RgbImage img;
    int64_t n = 0;
    while (src->read(img)) {
      ++n;
      SS_FUZZ_CHECK(img.width == src->width() && img.height == src->height(), "frame %lld is %dx%d, not %dx%d",
                    (long long)n, img.width, img.height, src->width(), src->height());
      SS_FUZZ_CHECK(img.rgb.size() == size_t(img.width) * img.height * 3, "frame %lld holds %zu bytes", (long long)n,
                    img.rgb.size());
      SS_FUZZ_CHECK(src->position() == n, "position %lld after %lld frames", (long long)src->position(), (long long)n);
    }
    SS_FUZZ_CHECK(n == images, "read %lld frames of %d", (long long)n, images);
    // The pairs the estimator would take, every other pair from frame 1.
    auto again = ss::est::FrameSource::open(dir);
    ss::est::PairReader pairs(*again, {1, 2, 0});
    int64_t j = 0;
    ss::RgbImage a, b;
    int64_t k = 0;
    while (pairs.next(j, a, b)) {
      SS_FUZZ_CHECK(j == 1 + 2 * k, "pair %lld starts at frame %lld", (long long)k, (long long)j);
      SS_FUZZ_CHECK(a.width == b.width && a.height == b.height, "pair %lld differs in size", (long long)k);
      ++k;
    }
    SS_FUZZ_CHECK(k == (images - 1) / 2, "%lld pairs from %d frames", (long long)k, images);
  } catch (const ss::Error& e) {
    ss::fuzz::expect_kind(e, {ss::ErrorKind::BadInput});
  }
  return 0;
}
