#include "server/fleet/publish_rate.hpp"

#include <algorithm>

namespace fima::fleet {

RateLimits rateLimits(double max_rate_hz, FleetClock::duration counters_interval) {
    const double hz = std::clamp(max_rate_hz, 0.01, 1000.0);
    RateLimits l;
    l.min_interval = std::chrono::duration_cast<FleetClock::duration>(std::chrono::duration<double>(1.0 / hz));
    l.counters_interval = counters_interval;
    return l;
}

DataDecision decideData(const DataClock& clock, bool changed, FleetClock::time_point now, const RateLimits& limits) {
    DataDecision d;
    const bool counters_due = !clock.last_counters || now - *clock.last_counters >= limits.counters_interval;
    const FleetClock::time_point counters_next =
        clock.last_counters ? *clock.last_counters + limits.counters_interval : now;
    const bool rate_ok = !clock.last_data || now - *clock.last_data >= limits.min_interval;
    if (changed || counters_due) {
        if (rate_ok) {
            d.send = true;
            d.counters = counters_due;
            d.next = now + limits.min_interval;
        } else {
            d.next = *clock.last_data + limits.min_interval;
        }
        return d;
    }
    d.next = counters_next;
    return d;
}

bool LogThrottle::allow(FleetClock::time_point now, std::uint64_t& suppressed) {
    if (last_ && now - *last_ < interval_) {
        held_ += 1;
        suppressed = held_;
        return false;
    }
    last_ = now;
    suppressed = held_;
    held_ = 0;
    return true;
}

} // namespace fima::fleet
