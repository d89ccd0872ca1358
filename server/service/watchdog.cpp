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
    const std::vector<LivenessSample> samples = sample_();
    while (cameras_.size() < samples.size())
        cameras_.push_back(monitor_);
    LivenessVerdict verdict;
    for (std::size_t k = 0; k < samples.size(); ++k) { // every monitor sees every sample: each keeps its own progress
        LivenessVerdict v = cameras_[k].check(samples[k]);
        if (v.alive || !verdict.alive) continue;
        verdict = std::move(v);
        if (samples.size() > 1) verdict.reason = "camera " + std::to_string(k + 1) + ": " + verdict.reason;
    }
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
