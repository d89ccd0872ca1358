// Which of many repeated events get written (refused logins from one address, by the thousand a
// second from a guesser): the first of each key in a window, then nothing from that key until
// the window has passed, when the next one is written with the count of those held back; and at
// most max_per_window written in all per window. So a flood adds a handful of rows to the event
// log (capped at 100,000 rows: the real events stay) and of lines to the journal, and the count
// is never lost.
// Thread-safety: thread-safe (one mutex).
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>

namespace fima::web {

struct EventThrottleOptions {
    std::chrono::seconds window{60};
    std::size_t max_per_window = 20; // events written in all per window
    std::size_t max_keys = 1024;     // keys remembered (the longest quiet forgotten first)
};

class EventThrottle {
  public:
    using Clock = std::chrono::steady_clock;

    explicit EventThrottle(EventThrottleOptions options = {}) : options_(options) {}

    // Whether the event of `key` at `now` is written: the number of this key's events held back
    // since its last written one (0: none), or null to hold this one back too.
    [[nodiscard]] std::optional<std::uint64_t> admit(std::string_view key, Clock::time_point now);

  private:
    struct Entry {
        Clock::time_point written{}; // the last written
        std::uint64_t held = 0;      // since then
    };
    const EventThrottleOptions options_;
    std::mutex mutex_; // guards the fields below
    std::map<std::string, Entry, std::less<>> entries_;
    Clock::time_point window_start_{};
    std::size_t written_in_window_ = 0;
};

} // namespace fima::web
