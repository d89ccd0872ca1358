#include "server/store/event_retention.hpp"

#include <algorithm>

namespace fima::server {

EventRetentionClock::EventRetentionClock(EventLogEnd at_start, std::int64_t wall_ms, Clock::time_point now)
    : start_(now), earlier_last_id_(at_start.last_id),
      start_ms_(at_start.last_id > 0 ? std::min(wall_ms, at_start.newest_ms) : wall_ms) {
    marks_.emplace_back(now, at_start.last_id);
}

EventAgeLimit EventRetentionClock::limit(Clock::time_point now, std::int64_t last_id,
                                         std::chrono::milliseconds retention) {
    // A mark every 1/256 of the retention at most: a year's retention keeps about 256 of them, and
    // this run's events go at most that much late.
    const auto spacing = std::max<Clock::duration>(retention / 256, std::chrono::seconds(1));
    if (now - marks_.back().first >= spacing) marks_.emplace_back(now, last_id);
    // The newest mark at least `retention` old covers every event of this run that old; the older
    // ones are needed no more.
    while (marks_.size() > 1 && now - marks_[1].first >= retention)
        marks_.pop_front();
    EventAgeLimit age;
    age.earlier_last_id = earlier_last_id_;
    age.run_aged_last_id = now - marks_.front().first >= retention ? marks_.front().second : earlier_last_id_;
    const auto since_start = std::chrono::duration_cast<std::chrono::milliseconds>(now - start_);
    age.before_ms = start_ms_ + since_start.count() - retention.count();
    return age;
}

} // namespace fima::server
