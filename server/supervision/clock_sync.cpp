#include "server/supervision/clock_sync.hpp"

#include <sys/timex.h>

#include <chrono>

namespace fima::server {

protocol::ClockSync clockSyncOf(const std::optional<KernelClockState>& state) {
    if (!state) return protocol::ClockSync::Unknown;
    constexpr long kUnsyncedMaxErrorUs = 16'000'000; // NTP_PHASE_LIMIT-based bound the kernel sets when free-running
    const bool synced =
        (state->status & STA_UNSYNC) == 0 && state->state != TIME_ERROR && state->max_error_us < kUnsyncedMaxErrorUs;
    return synced ? protocol::ClockSync::Synchronised : protocol::ClockSync::NotSynchronised;
}

std::optional<KernelClockState> kernelClockState() {
    timex t{};
    t.modes = 0; // read only
    const int rc = adjtimex(&t);
    if (rc < 0) return std::nullopt;
    return KernelClockState{t.status, t.maxerror, rc};
}

protocol::ClockSync ClockSyncCache::current() {
    const std::int64_t now = std::chrono::steady_clock::now().time_since_epoch().count();
    const std::int64_t checked = checked_ns_.load(std::memory_order_acquire);
    if (checked == 0 || now - checked >= 1'000'000'000) {
        value_.store(static_cast<std::uint8_t>(clockSyncOf(kernelClockState())), std::memory_order_relaxed);
        checked_ns_.store(now, std::memory_order_release);
    }
    return static_cast<protocol::ClockSync>(value_.load(std::memory_order_relaxed));
}

} // namespace fima::server
