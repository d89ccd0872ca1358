#include "server/pipeline/degraded_image.hpp"

#include <cstdio>

namespace fima::server {

std::string poorFrameReason(const FrameEvidence& frame, const DegradedImageOptions& options) {
    char buf[160];
    const detect::ImageQuality& q = frame.quality;
    if (q.white < options.min_white && frame.exposure_at_limit) {
        std::snprintf(buf, sizeof buf,
                      "too dark: white %.0f grey levels at the exposure's limits, at least %.0f needed", q.white,
                      options.min_white);
        return buf;
    }
    if (frame.marker_in_view && q.snr() < options.min_snr) {
        std::snprintf(
            buf, sizeof buf,
            "too noisy for its contrast: contrast %.0f over noise %.1f grey levels (%.1f, at least %.0f needed)",
            q.white - q.black, q.noise, q.snr(), options.min_snr);
        return buf;
    }
    return {};
}

std::optional<bool> DegradedImageMonitor::update(const FrameEvidence& frame, Clock::time_point now) {
    std::string why = poorFrameReason(frame, options_);
    const bool poor = !why.empty();
    if (poor) reason_ = std::move(why);
    if (!run_start_ || poor != run_poor_) {
        run_start_ = now;
        run_poor_ = poor;
        run_frames_ = 0;
    }
    ++run_frames_;
    const auto lasted = now - *run_start_;
    if (!degraded_ && poor && lasted >= options_.raise_after && run_frames_ >= options_.min_frames) {
        degraded_ = true;
        return true;
    }
    if (degraded_ && !poor && lasted >= options_.clear_after && run_frames_ >= options_.min_frames) {
        degraded_ = false;
        return false;
    }
    return std::nullopt;
}

} // namespace fima::server
