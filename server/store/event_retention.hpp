// Which events the log's retention may delete by age, on clocks that a step of the system clock
// (NTP, an operator, an RTC that was wrong at boot) cannot move (docs/store.md §5, "Retention
// and the clock"). Events carry the wall time they were written at (for people); their age is not
// read from it alone:
// - events of this run are aged on the monotonic clock: the service notes the log's last id now
//   and then (marks), and an event is older than the retention once a mark taken at least that
//   long ago covers its id;
// - events of earlier runs are aged by their time_ms against the wall time at this run's start,
//   taken no later than the newest of them (so the time the reader was stopped does not count),
//   plus the monotonic time since.
// So a step, forward or back, while running or before the start, can make an event go late, never
// early. Thread-safety: thread-bound (the service's io thread).
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <utility>

#include "server/store/store.hpp"

namespace fima::server {

class EventRetentionClock {
  public:
    using Clock = std::chrono::steady_clock;

    // At the service's start, before it appends an event: the log's end then, the wall clock now.
    EventRetentionClock(EventLogEnd at_start, std::int64_t wall_ms, Clock::time_point now);

    // The age limit of a prune at `now`, the log's last id being `last_id`.
    [[nodiscard]] EventAgeLimit limit(Clock::time_point now, std::int64_t last_id, std::chrono::milliseconds retention);

    [[nodiscard]] std::size_t marks() const { return marks_.size(); } // bounded: about 256 at most

  private:
    Clock::time_point start_;
    std::int64_t earlier_last_id_ = 0;
    std::int64_t start_ms_ = 0;                                    // the wall time this run's clock starts from
    std::deque<std::pair<Clock::time_point, std::int64_t>> marks_; // (when, the log's last id then), oldest first
};

} // namespace fima::server
