#include "nn/arena.h"

#include <cstring>

#include "core/error.h"
#include "nn/heap.h"

namespace ss::nn {

static std::size_t round_up(std::size_t n, std::size_t a) { return (n + a - 1) / a * a; }

void Arena::reserve(std::size_t bytes) {
  if (bytes <= capacity_) return;
  if (used_ != 0) throw Error(ErrorKind::Internal, "Arena::reserve while allocations are live");
  block_.reset();  // the old block goes before the new one is mapped: no peak of both
  capacity_ = 0;
  // The block is mapped lazily, so the kernel would not refuse it here: a
  // frame too large for the machine would run until it swapped or was
  // killed. Refused now, in one line, with what it needs.
  const std::size_t avail = available_memory_bytes();
  if (bytes > avail)
    throw Error(ErrorKind::BadInput, "this input size needs " + std::to_string(bytes >> 20) +
                                         " MiB of working memory for the network, and " +
                                         std::to_string(avail >> 20) +
                                         " MiB are available (free memory, ulimit -v, cgroup); use smaller frames");
  block_ = ss::nn::alloc_floats_lazily_zeroed(bytes / sizeof(float) + 1);
  capacity_ = bytes;
}

std::size_t Arena::bytes_for_floats(std::size_t n) { return round_up(padded_floats(n) * sizeof(float), kTensorAlign); }

float* Arena::alloc_floats(std::size_t n) {
  const std::size_t bytes = bytes_for_floats(n);
  if (used_ + bytes > capacity_)
    throw Error(ErrorKind::Internal, "arena exhausted: need " + std::to_string(used_ + bytes) +
                                         " bytes, planned " + std::to_string(capacity_));
  float* p = reinterpret_cast<float*>(reinterpret_cast<char*>(block_.get()) + used_);
  used_ += bytes;
  if (used_ > high_water_) high_water_ = used_;
  return p;
}

Tensor Arena::alloc_uninit(Shape s) { return Tensor(alloc_floats(s.numel()), s); }

Tensor Arena::alloc(Shape s) {
  Tensor t = alloc_uninit(s);
  std::memset(t.data(), 0, padded_floats(s.numel()) * sizeof(float));
  return t;
}

Tensor ArenaPass::alloc(Shape s) {
  if (!planning()) return arena_->alloc(s);
  planner_.add(s);
  return Tensor(nullptr, s);
}

Tensor ArenaPass::alloc_uninit(Shape s) {
  if (!planning()) return arena_->alloc_uninit(s);
  planner_.add(s);
  return Tensor(nullptr, s);
}

float* ArenaPass::alloc_floats(std::size_t n) {
  if (!planning()) return arena_->alloc_floats(n);
  planner_.add_floats(n);
  return nullptr;
}

}  // namespace ss::nn
