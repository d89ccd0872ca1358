#include "server/pipeline/rolling_stats.hpp"

#include <algorithm>
#include <cmath>

namespace fima::server {

RollingStats::RollingStats(std::size_t capacity, std::chrono::milliseconds rate_window)
    : ring_(std::max<std::size_t>(capacity, 1)), window_(rate_window) {
    scratch_.reserve(ring_.size());
}

void RollingStats::add(double value, SteadyClock::time_point when) {
    ring_[next_] = {value, when};
    next_ = (next_ + 1) % ring_.size();
    count_ = std::min(count_ + 1, ring_.size());
}

double RollingStats::percentile(double p) const {
    if (count_ == 0) return 0;
    scratch_.clear();
    for (std::size_t i = 0; i < count_; ++i)
        scratch_.push_back(ring_[i].value);
    const double rank = std::clamp(p, 0.0, 1.0) * static_cast<double>(count_ - 1);
    const auto k = static_cast<std::size_t>(std::lround(rank));
    std::nth_element(scratch_.begin(), scratch_.begin() + static_cast<std::ptrdiff_t>(k), scratch_.end());
    return scratch_[k];
}

double RollingStats::ratePerSecond(SteadyClock::time_point now) const {
    std::size_t n = 0;
    SteadyClock::time_point oldest = now;
    for (std::size_t i = 0; i < count_; ++i) {
        if (now - ring_[i].when <= window_) {
            ++n;
            oldest = std::min(oldest, ring_[i].when);
        }
    }
    if (n == 0) return 0;
    // Every sample kept lies in the window and the ring is full: older events of the window were
    // overwritten, so measure over the span the ring still holds.
    if (n == ring_.size()) {
        const double span = std::chrono::duration<double>(now - oldest).count();
        return span > 0 ? static_cast<double>(n - 1) / span : 0;
    }
    return static_cast<double>(n) / std::chrono::duration<double>(window_).count();
}

} // namespace fima::server
