// Polling for what another thread makes true (a listener's client served, a subscriber counted):
// shared by the listeners' tests.
#pragma once

#include <chrono>
#include <thread>

namespace fima::testing {

// Polls `done` every 2 ms until it holds or `limit` passes; false then.
template <typename F>
bool waitFor(F done, std::chrono::milliseconds limit = std::chrono::seconds(10)) {
    const auto until = std::chrono::steady_clock::now() + limit;
    while (!done()) {
        if (std::chrono::steady_clock::now() > until) return false;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return true;
}

} // namespace fima::testing
