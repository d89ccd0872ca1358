// A pacing clock (server/camera/pacing.hpp) for the paced sources' tests (replay, simulated camera):
// it only moves when told to, and remembers every wait.
#pragma once

#include <algorithm>
#include <chrono>
#include <vector>

#include "server/camera/pacing.hpp"

namespace fima::server::testing {

struct FakeClock {
    SteadyClock::time_point now = SteadyClock::time_point(std::chrono::seconds(100));
    std::vector<SteadyClock::time_point> sleeps;
    PacingClock pacing() {
        return {[this] { return now; },
                [this](SteadyClock::time_point t) {
                    sleeps.push_back(t);
                    now = std::max(now, t);
                }};
    }
};

} // namespace fima::server::testing
