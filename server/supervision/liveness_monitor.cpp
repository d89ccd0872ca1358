#include "server/supervision/liveness_monitor.hpp"

namespace fima::server {
namespace {

std::string seconds(std::chrono::steady_clock::duration d) {
    const auto tenths = std::chrono::duration_cast<std::chrono::milliseconds>(d).count() / 100;
    return std::to_string(tenths / 10) + "." + std::to_string(tenths % 10) + " s";
}

} // namespace

Expected<LivenessMonitor> LivenessMonitor::create(std::chrono::milliseconds stall_limit) {
    if (stall_limit <= std::chrono::milliseconds::zero())
        return invalidArgument("the watchdog's stall limit must be positive");
    return LivenessMonitor(stall_limit);
}

LivenessVerdict LivenessMonitor::check(const LivenessSample& s) {
    // Progress: a result emitted since the last sample, or nothing held (an idle pipeline).
    if (!last_emitted_ || s.emitted != *last_emitted_ || s.pending == 0) last_progress_ = s.now;
    last_emitted_ = s.emitted;

    if (s.now - s.capture_heartbeat > stall_limit_)
        return {false, "the capture loop has not run for " + seconds(s.now - s.capture_heartbeat)};
    if (s.capture == CaptureState::Reading && s.now - s.last_frame > stall_limit_)
        return {false, "the camera is said to deliver and has given no frame for " + seconds(s.now - s.last_frame)};
    if (s.now - last_progress_ > stall_limit_)
        return {false, "the pipeline holds " + std::to_string(s.pending) + " frames and has emitted none for " +
                           seconds(s.now - last_progress_)};
    return {};
}

} // namespace fima::server
