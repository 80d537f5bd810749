// Arena: one aligned block reserved up front for a given input resolution, then
// handed out by bumping a pointer. Models size it with a planning pass before
// inference, so the update iterations never touch the heap. It never grows:
// exceeding the plan is a bug and throws instead of silently allocating.
#pragma once
#include <cstddef>
#include <memory>

#include "nn/tensor.h"

namespace ss::nn {

class Arena {
 public:
  Arena() = default;
  Arena(const Arena&) = delete;
  Arena& operator=(const Arena&) = delete;

  // Replaces the block with one of at least `bytes` bytes (no-op if already big enough).
  void reserve(std::size_t bytes);
  // Bytes a tensor of this shape takes in the arena (padded and aligned).
  static std::size_t bytes_for(Shape s);

  Tensor alloc(Shape s);                // zero-filled
  Tensor alloc_uninit(Shape s);         // contents undefined
  float* alloc_floats(std::size_t n);   // scratch, contents undefined

  // Everything allocated after mark() is released by release(mark).
  std::size_t mark() const { return used_; }
  void release(std::size_t mark) { used_ = mark; }
  void reset() { used_ = 0; high_water_ = 0; }

  std::size_t capacity() const { return capacity_; }
  std::size_t used() const { return used_; }
  std::size_t high_water() const { return high_water_; }

 private:
  std::shared_ptr<float> block_;
  std::size_t capacity_ = 0, used_ = 0, high_water_ = 0;
};

// Counts bytes instead of allocating: run a model's allocation sequence through
// it once to learn the arena size for a resolution.
// mark()/release() mirror the Arena's, so a layout whose phases reuse the
// same bytes (buffers never live at the same time) plans the high-water mark,
// not the sum.
class ArenaPlanner {
 public:
  void add(Shape s) { grow(Arena::bytes_for(s)); }
  void add_floats(std::size_t n) { grow(padded_floats(n) * sizeof(float)); }
  std::size_t mark() const { return used_; }
  void release(std::size_t mark) { used_ = mark; }
  std::size_t bytes() const { return high_water_; }

 private:
  void grow(std::size_t b) {
    used_ += b;
    if (used_ > high_water_) high_water_ = used_;
  }
  std::size_t used_ = 0, high_water_ = 0;
};

}  // namespace ss::nn
