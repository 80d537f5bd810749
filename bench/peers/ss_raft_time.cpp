// shutterscope's side of the peer benchmark: one process per measurement, so
// the parent's wait4() peak RSS is this engine's alone. Same protocol as the
// peers: one warm-up frame pair (plans the arena), then `reps` timed ones,
// median printed as one JSON line. Weights come from an HDF5 file with the real
// manifest (the committed random fixtures will do: speed does not depend on
// the values). Built by run_peers.sh against a build dir's static libraries;
// not part of the product or the test suite.
//
//   ss_raft_time WEIGHTS.h5 HEIGHT WIDTH ITERS THREADS REPS [auto|allpairs|alternate [PAIR.u8]]
//
// PAIR.u8, when given, holds both frames as raw uint8 RGB, (2, HEIGHT, WIDTH, 3)
// (run_peers.py writes it so that every engine sees the same pixels);
// otherwise the frames are made here.
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "bench/textured_frame.h"
#include "core/error.h"
#include "models/raft.h"
#include "nn/heap.h"

using namespace ss;

namespace {

ss::RgbImage frame(int w, int h, int dx, int dy) { return ss::bench::textured_frame(w, h, dx, dy); }

// Both frames of a raw (2, h, w, 3) uint8 file.
bool read_pair(const std::string& path, int w, int h, ss::RgbImage& a, ss::RgbImage& b) {
  std::ifstream f(path, std::ios::binary);
  const std::size_t n = std::size_t(w) * h * 3;
  for (ss::RgbImage* im : {&a, &b}) {
    im->width = w;
    im->height = h;
    im->rgb.resize(n);  // (h, w, 3)
    if (!f.read(reinterpret_cast<char*>(im->rgb.data()), std::streamsize(n))) return false;
  }
  return f.peek() == std::char_traits<char>::eof();
}

}  // namespace

int main(int argc, char** argv) {
  ss::nn::retain_freed_heap_memory();  // as the shutterscope executable does
  ss::nn::back_heap_with_huge_pages();
  if (argc < 7) {
    std::fprintf(stderr, "usage: %s WEIGHTS.h5 HEIGHT WIDTH ITERS THREADS REPS [auto|allpairs|alternate [PAIR.u8]]\n",
                 argv[0]);
    return 2;
  }
  try {
    const std::string weights = argv[1];
    const int H = std::atoi(argv[2]), W = std::atoi(argv[3]), iters = std::atoi(argv[4]);
    const int threads = std::atoi(argv[5]), reps = std::atoi(argv[6]);
    const std::string corr = argc > 7 ? argv[7] : "auto";
    // reps = 0: only the first call, to report the arena size (memory.sh).
    if (H <= 0 || W <= 0 || iters <= 0 || threads <= 0 || reps < 0) {
      std::fprintf(stderr, "sizes, iterations and threads must be positive, reps >= 0\n");
      return 2;
    }
    omp_set_num_threads(threads);
    models::Raft model(nn::WeightStore::load(weights));
    model.options().iterations = iters;
    model.options().corr = corr == "allpairs"    ? models::CorrMode::AllPairs
                           : corr == "alternate" ? models::CorrMode::Alternate
                                                 : models::CorrMode::Auto;
    ss::RgbImage a, b;
    if (argc > 8) {
      if (!read_pair(argv[8], W, H, a, b)) {
        std::fprintf(stderr, "error: %s is not a (2, %d, %d, 3) uint8 file\n", argv[8], H, W);
        return 1;
      }
    } else {
      a = frame(W, H, 0, 0);
      b = frame(W, H, 3, 2);
    }
    nn::Tensor flow = model.flow(a, b);  // warm-up; (2, H, W)
    std::vector<double> times;
    for (int r = 0; r < reps; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      flow = model.flow(a, b);  // (2, H, W)
      times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    std::vector<double> sorted = times;
    std::sort(sorted.begin(), sorted.end());
    const double median = reps == 0 ? 0.0 : reps % 2 ? sorted[reps / 2] : 0.5 * (sorted[reps / 2 - 1] + sorted[reps / 2]);
    std::printf("{\"engine\": \"shutterscope\", \"model\": \"%s\", \"median_s\": %.4f, \"runs_s\": [", model.name().c_str(),
                median);
    for (int r = 0; r < reps; ++r) std::printf("%s%.4f", r ? ", " : "", times[r]);
    std::printf("], \"arena_mib\": %.1f, \"corr\": \"%s\", \"flow_u00\": %.6g}\n", double(model.arena_bytes()) / (1 << 20),
                model.corr_mode_for(H, W) == models::CorrMode::AllPairs ? "allpairs" : "alternate", flow.at(0, 0, 0));
    return 0;
  } catch (const Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
