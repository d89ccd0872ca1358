#include "core/common/heap.hpp"

#include <cstdlib> // defines __GLIBC__ where the C library is glibc

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace fima {

void keepFreedMemoryForReuse() {
#if defined(__GLIBC__)
    constexpr int kMiB = 1 << 20;
    // Setting either turns glibc's dynamic thresholds off; 32 MiB is its largest mmap threshold.
    // NOLINTNEXTLINE(concurrency-mt-unsafe): called once, before other threads run (heap.hpp)
    mallopt(M_MMAP_THRESHOLD, 32 * kMiB);
    mallopt(M_TRIM_THRESHOLD, 256 * kMiB); // NOLINT(concurrency-mt-unsafe): as above
#endif
}

} // namespace fima
