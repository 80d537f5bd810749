#include "nn/tensor.h"

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <new>
#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "core/error.h"

namespace ss::nn {

std::shared_ptr<float> alloc_floats(std::size_t n) {
  const std::size_t bytes = padded_floats(n) * sizeof(float);
  void* p = std::aligned_alloc(kTensorAlign, (bytes + kTensorAlign - 1) / kTensorAlign * kTensorAlign);
  if (!p) throw std::bad_alloc();
  std::memset(p, 0, bytes);
  return std::shared_ptr<float>(static_cast<float*>(p), [](float* q) { std::free(q); });
}

std::shared_ptr<float> alloc_floats_lazily_zeroed(std::size_t n) {
#if defined(__linux__)
  constexpr std::size_t kHugePage = std::size_t(2) << 20;
  const std::size_t bytes = padded_floats(n) * sizeof(float);
  if (bytes >= 2 * kHugePage) {
    // Over-map by one huge page so the block can start on a 2 MiB boundary
    // (a huge page is only used for an aligned 2 MiB range).
    const std::size_t mapped = bytes + kHugePage;
    void* base = mmap(nullptr, mapped, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (base == MAP_FAILED) throw std::bad_alloc();
    const std::uintptr_t b = reinterpret_cast<std::uintptr_t>(base);
    char* start = reinterpret_cast<char*>((b + kHugePage - 1) / kHugePage * kHugePage);
#if defined(MADV_HUGEPAGE)
    madvise(start, bytes, MADV_HUGEPAGE);  // advice only: without THP the pages stay 4 KiB
#endif
#if defined(MADV_DONTFORK)
    // The weight reader's child (nn/child_process.h) never touches tensors:
    // left out of it, fork copies none of their page tables and the
    // parent takes no copy-on-write faults on them afterwards.
    madvise(base, mapped, MADV_DONTFORK);
#endif
    return std::shared_ptr<float>(reinterpret_cast<float*>(start), [base, mapped](float*) { munmap(base, mapped); });
  }
#endif
  return alloc_floats(n);
}

std::string Shape::str() const {
  return "(" + std::to_string(c) + "," + std::to_string(h) + "," + std::to_string(w) + ")";
}

Tensor Tensor::zeros(Shape s) {
  Tensor t;
  t.owner_ = alloc_floats(s.numel());
  t.data_ = t.owner_.get();
  t.shape_ = s;
  return t;
}

Tensor Tensor::channels(int c0, int n) const {
  if (c0 < 0 || n < 0 || c0 + n > shape_.c)
    throw Error(ErrorKind::Internal, "Tensor::channels out of range: " + std::to_string(c0) + "+" +
                                         std::to_string(n) + " of " + shape_.str());
  Tensor t = *this;
  t.data_ = data_ + c0 * plane();
  t.shape_.c = n;
  return t;
}

Tensor Tensor::reshaped(Shape s) const {
  if (s.numel() != numel())
    throw Error(ErrorKind::Internal, "Tensor::reshaped " + shape_.str() + " -> " + s.str());
  Tensor t = *this;
  t.shape_ = s;
  return t;
}

Tensor Tensor::clone() const {
  Tensor t = zeros(shape_);
  if (numel()) std::memcpy(t.data_, data_, numel() * sizeof(float));
  return t;
}

}  // namespace ss::nn
