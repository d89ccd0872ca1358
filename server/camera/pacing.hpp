// The clock a paced source (replay, simulated camera) waits on: the system's steady clock, or a
// test's own, so that pacing is tested without timing anything.
// Thread-safety: a value type; system()'s functions are reentrant.
#pragma once

#include <functional>
#include <thread>

#include "server/camera/frame.hpp"

namespace fima::server {

struct PacingClock {
    std::function<SteadyClock::time_point()> now;
    std::function<void(SteadyClock::time_point)> sleep_until;

    [[nodiscard]] static PacingClock system() {
        return {[] { return SteadyClock::now(); }, [](SteadyClock::time_point t) { std::this_thread::sleep_until(t); }};
    }
};

} // namespace fima::server
