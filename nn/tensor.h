// Tensor: a float32 CHW view (batch is always 1 in this engine), optionally
// owning its storage. Storage is 64-byte aligned and padded to a multiple of 16
// floats so SIMD kernels may read (never write) a full vector past the end.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace ss::nn {

constexpr std::size_t kTensorAlign = 64;     // bytes: one cache line, one AVX-512 vector
constexpr std::size_t kTensorPadFloats = 16; // tail slack for vector over-reads

// Rounds a float count up to the padded allocation size.
inline std::size_t padded_floats(std::size_t n) {
  return (n + kTensorPadFloats - 1) / kTensorPadFloats * kTensorPadFloats + kTensorPadFloats;
}

// Allocates aligned, zeroed float storage owned by a shared_ptr.
std::shared_ptr<float> alloc_floats(std::size_t n);
// The same for one large, long-lived block (an arena): on Linux, from
// its own anonymous mapping, which the kernel zero-fills page by page on
// first touch, advised for transparent huge pages. No memset: a page the run
// never touches costs nothing, and a 2 MiB huge page takes one fault instead
// of 512 (BENCHMARKS.md, "The arena without an up-front memset": zeroing
// RAFT's arena up front cost about 0.1 s of every `flow` run on this
// project's VM). Elsewhere, and for small blocks, it is alloc_floats.
std::shared_ptr<float> alloc_floats_lazily_zeroed(std::size_t n);

// A caller-owned block of kernel scratch: where it starts and how many floats
// it holds, so every kernel can check it got enough (kernels/conv2d.h).
// Planning passes (nn/arena.h) hand out a null block of the planned size.
struct Scratch {
  float* data = nullptr;
  std::size_t floats = 0;
};

struct Shape {
  int c = 0, h = 0, w = 0;
  std::size_t numel() const { return std::size_t(c) * h * w; }
  bool operator==(const Shape& o) const { return c == o.c && h == o.h && w == o.w; }
  bool operator!=(const Shape& o) const { return !(*this == o); }
  std::string str() const;
};

class Tensor {
 public:
  Tensor() = default;
  // A non-owning view over external memory (arena, weight store, caller buffer).
  Tensor(float* data, Shape s) : data_(data), shape_(s) {}
  // An owning tensor with fresh zeroed storage.
  static Tensor zeros(Shape s);

  float* data() const { return data_; }
  const Shape& shape() const { return shape_; }
  int c() const { return shape_.c; }
  int h() const { return shape_.h; }
  int w() const { return shape_.w; }
  std::size_t numel() const { return shape_.numel(); }
  std::size_t plane() const { return std::size_t(shape_.h) * shape_.w; }
  bool empty() const { return data_ == nullptr || numel() == 0; }

  float* channel(int ci) const { return data_ + ci * plane(); }
  float& at(int ci, int y, int x) const { return data_[(ci * std::size_t(shape_.h) + y) * shape_.w + x]; }

  // Channels [c0, c0+n) as a view: CHW channel slices stay contiguous.
  Tensor channels(int c0, int n) const;
  // The same memory reinterpreted with another shape of equal numel.
  Tensor reshaped(Shape s) const;
  // A deep copy with its own storage.
  Tensor clone() const;

 private:
  float* data_ = nullptr;
  Shape shape_;
  std::shared_ptr<float> owner_;  // empty for views
};

}  // namespace ss::nn
