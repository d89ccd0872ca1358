// How often the fleet publisher sends (fleet_publisher.hpp), as pure functions of the times passed
// in: a camera's data go out on change, at most max_rate_hz (so that 40 readers at 60 fps give the
// broker 400 messages a second, not 2400), with the counters at least every counters interval;
// and the log's connection events at most once a minute (a broker that stays away does not fill
// the event log).
// Thread-safety: pure functions and value types; reentrant.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>

namespace fima::fleet {

using FleetClock = std::chrono::steady_clock;

struct RateLimits {
    FleetClock::duration min_interval = std::chrono::milliseconds(100); // 1 / max_rate_hz
    FleetClock::duration counters_interval = std::chrono::seconds(5);
};
// The limits for `max_rate_hz` (clamped to 0.01..1000 Hz).
[[nodiscard]] RateLimits rateLimits(double max_rate_hz, FleetClock::duration counters_interval);

// What one camera (or the node) last sent.
struct DataClock {
    std::optional<FleetClock::time_point> last_data;     // the last DATA message
    std::optional<FleetClock::time_point> last_counters; // the last time the counters were due and looked at
};

struct DataDecision {
    bool send = false;     // a DATA message may go now
    bool counters = false; // ... with the counters (they are due)
    // When to look again (a change held back by the rate limit, or the counters' next turn).
    FleetClock::time_point next;
};

// `changed`: a Result or Status metric differs from what was sent. A change goes at once when the
// last DATA is at least min_interval old (or there was none), else at last + min_interval; the
// counters are due counters_interval after their last turn (at once before the first), and go
// under the same rate limit.
[[nodiscard]] DataDecision decideData(const DataClock& clock, bool changed, FleetClock::time_point now,
                                      const RateLimits& limits);

// Connection events for the log: the first always, then at most one per `interval`; those held
// back are counted and said with the next one.
class LogThrottle {
  public:
    explicit LogThrottle(FleetClock::duration interval = std::chrono::minutes(1)) : interval_(interval) {}
    // Whether to log an event now; `suppressed` is set to how many were held back since the last.
    [[nodiscard]] bool allow(FleetClock::time_point now, std::uint64_t& suppressed);

  private:
    FleetClock::duration interval_;
    std::optional<FleetClock::time_point> last_;
    std::uint64_t held_ = 0;
};

} // namespace fima::fleet
