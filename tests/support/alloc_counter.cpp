#include "tests/support/alloc_counter.hpp"
#include "tests/support/sanitizers.hpp"

#include <atomic>
#include <cerrno>
#include <cstddef>

// The sanitizers replace the allocator themselves.
#define FIMA_ALLOC_COUNTER (!FIMA_TEST_ASAN && !FIMA_TEST_TSAN)

namespace {

std::atomic<bool> g_counting{false};
std::atomic<std::uint64_t> g_allocations{0};
std::atomic<std::uint64_t> g_bytes{0};

} // namespace

#if FIMA_ALLOC_COUNTER
namespace {

inline void note(std::size_t bytes) {
    if (g_counting.load(std::memory_order_relaxed)) {
        g_allocations.fetch_add(1, std::memory_order_relaxed);
        g_bytes.fetch_add(bytes, std::memory_order_relaxed);
    }
}

} // namespace

// glibc's own allocator entry points, exported for exactly this use.
// NOLINTBEGIN(bugprone-reserved-identifier,cert-dcl37-c,cert-dcl51-cpp)
extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* ptr, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void* __libc_valloc(std::size_t size);
void* __libc_pvalloc(std::size_t size);
void __libc_free(void* ptr);

void* malloc(std::size_t size) noexcept {
    note(size);
    return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
    note(count * size);
    return __libc_calloc(count, size);
}
void* realloc(void* ptr, std::size_t size) noexcept {
    note(size);
    return __libc_realloc(ptr, size);
}
void free(void* ptr) noexcept { __libc_free(ptr); }
int posix_memalign(void** out, std::size_t alignment, std::size_t size) noexcept {
    if (alignment == 0 || (alignment & (alignment - 1)) != 0 || alignment % sizeof(void*) != 0) return EINVAL;
    void* p = __libc_memalign(alignment, size);
    if (p == nullptr) return ENOMEM;
    note(size);
    *out = p;
    return 0;
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
    note(size);
    return __libc_memalign(alignment, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
    note(size);
    return __libc_memalign(alignment, size);
}
void* valloc(std::size_t size) noexcept {
    note(size);
    return __libc_valloc(size);
}
void* pvalloc(std::size_t size) noexcept {
    note(size);
    return __libc_pvalloc(size);
}
}
// NOLINTEND(bugprone-reserved-identifier,cert-dcl37-c,cert-dcl51-cpp)
#endif

namespace fima::test {

bool allocCounterAvailable() { return FIMA_ALLOC_COUNTER != 0; }

AllocScope::AllocScope() {
    g_allocations.store(0, std::memory_order_relaxed);
    g_bytes.store(0, std::memory_order_relaxed);
    g_counting.store(true, std::memory_order_seq_cst);
}

AllocScope::~AllocScope() { g_counting.store(false, std::memory_order_seq_cst); }

AllocCounts AllocScope::counts() const {
    return {g_allocations.load(std::memory_order_relaxed), g_bytes.load(std::memory_order_relaxed)};
}

} // namespace fima::test
