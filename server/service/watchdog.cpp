#include "server/service/watchdog.hpp"

#include <algorithm>
#include <utility>

namespace fima::server {

WatchdogTiming watchdogTiming(std::chrono::microseconds timeout) {
    using std::chrono::milliseconds;
    const auto timeout_ms = std::chrono::duration_cast<milliseconds>(timeout);
    return {std::clamp(timeout_ms / 2, milliseconds(1), milliseconds(10000)),
            std::clamp(timeout_ms / 4, milliseconds(1), milliseconds(1000))};
}

Watchdog::Watchdog(LivenessMonitor monitor, Sample sample, Ping ping, Log log)
    : monitor_(monitor), sample_(std::move(sample)), ping_(std::move(ping)), log_(std::move(log)) {}

bool Watchdog::tick() {
    const LivenessVerdict verdict = monitor_.check(sample_());
    if (verdict.alive) {
        if (!alive_) log_(EventLevel::Info, "the reader makes progress again: pinging", true);
        const bool sent = ping_();
        if (!sent && !ping_failed_) log_(EventLevel::Warning, "cannot send WATCHDOG=1 to NOTIFY_SOCKET", false);
        ping_failed_ = !sent; // said once per run of failures
    } else if (alive_) {
        log_(EventLevel::Error, verdict.reason + ": no more pings, systemd restarts the service unless it recovers",
             true);
    }
    alive_ = verdict.alive;
    return verdict.alive;
}

} // namespace fima::server
