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
  // Bytes a tensor of this shape, or n floats of scratch, take in the arena
  // (padded and aligned).
  static std::size_t bytes_for(Shape s) { return bytes_for_floats(s.numel()); }
  static std::size_t bytes_for_floats(std::size_t n);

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
  void add_floats(std::size_t n) { grow(Arena::bytes_for_floats(n)); }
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

// One run of a model's allocation sequence, either planning (an ArenaPlanner
// counts; tensors have no storage, scratch is null) or carving an arena that
// was reserved with the plan. A model writes its buffer list once against this
// and runs it twice, so the plan and the layout cannot disagree.
class ArenaPass {
 public:
  ArenaPass() = default;  // planning
  explicit ArenaPass(Arena& a) : arena_(&a) {}

  bool planning() const { return arena_ == nullptr; }
  Tensor alloc(Shape s);         // zero-filled
  Tensor alloc_uninit(Shape s);  // contents undefined
  float* alloc_floats(std::size_t n);
  // n floats of kernel scratch, with its size (data null when planning).
  Scratch scratch(std::size_t n) { return {alloc_floats(n), n}; }
  std::size_t mark() const { return planning() ? planner_.mark() : arena_->mark(); }
  void release(std::size_t m) { planning() ? planner_.release(m) : arena_->release(m); }
  // What a planning pass reached: the arena size the layout needs.
  std::size_t planned_bytes() const { return planner_.bytes(); }

 private:
  Arena* arena_ = nullptr;
  ArenaPlanner planner_;
};

// The arena bytes a model's layout needs: `layout(pass)` run once on a
// planning pass. Every model sizes its arena this way and then runs the same
// layout on a carving pass (nn::ArenaPass(arena)), e.g.
//   arena_.reserve(nn::planned_bytes([&](nn::ArenaPass& p) { layout(p, h, w); }));
//   nn::ArenaPass carving(arena_);
//   b_ = layout(carving, h, w);
template <class Layout>
std::size_t planned_bytes(Layout&& layout) {
  ArenaPass planning;
  layout(planning);
  return planning.planned_bytes();
}

}  // namespace ss::nn
