#include "web/event_throttle.hpp"

#include <algorithm>
#include <utility>

namespace fima::web {

std::optional<std::uint64_t> EventThrottle::admit(std::string_view key, Clock::time_point now) {
    const std::lock_guard lock(mutex_);
    if (now - window_start_ >= options_.window) {
        window_start_ = now;
        written_in_window_ = 0;
    }
    auto it = entries_.find(key);
    if (it == entries_.end()) {
        if (entries_.size() >= options_.max_keys) {
            const auto quiet = std::min_element(entries_.begin(), entries_.end(), [](const auto& a, const auto& b) {
                return a.second.written < b.second.written;
            });
            entries_.erase(quiet);
        }
        it = entries_.emplace(std::string(key), Entry{now - options_.window, 0}).first;
    }
    Entry& e = it->second;
    if (now - e.written < options_.window || written_in_window_ >= options_.max_per_window) {
        e.held += 1;
        return std::nullopt;
    }
    written_in_window_ += 1;
    e.written = now;
    return std::exchange(e.held, 0);
}

} // namespace fima::web
