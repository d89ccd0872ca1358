// Counts heap allocations of the whole process while counting is on: an executable that links
// alloc_counter.cpp replaces malloc, calloc, realloc, posix_memalign, aligned_alloc, memalign,
// valloc and pvalloc with counting versions that forward to glibc's own (__libc_malloc...).
// operator new, OpenCV's fastMalloc (posix_memalign) and ZXing all end there.
// Under AddressSanitizer or ThreadSanitizer (which replace malloc themselves) nothing is replaced
// and `available()` is false: callers skip and say so.
// Thread-safety: the counters are atomic; `Scope`s must not nest or overlap.
#pragma once

#include <cstdint>

namespace fima::test {

struct AllocCounts {
    std::uint64_t allocations = 0; // calls that returned a new block (realloc included)
    std::uint64_t bytes = 0;       // bytes asked for by them
};

// False where the allocator is not replaced (sanitizer builds).
[[nodiscard]] bool allocCounterAvailable();

// Counts the allocations made between its construction and `counts()`.
class AllocScope {
  public:
    AllocScope();
    ~AllocScope();
    AllocScope(const AllocScope&) = delete;
    AllocScope& operator=(const AllocScope&) = delete;
    [[nodiscard]] AllocCounts counts() const;
};

} // namespace fima::test
