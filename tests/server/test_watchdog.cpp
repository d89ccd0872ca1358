// server/service/watchdog: the systemd watchdog's timing and its pings, in process with the real
// LivenessMonitor: pings while alive, none in a stall, each change of the verdict logged once,
// a ping that cannot be sent said once per run of failures.
#include <gtest/gtest.h>

#include <vector>

#include "server/service/watchdog.hpp"

using fima::server::EventLevel;
using fima::server::LivenessSample;
using fima::server::Watchdog;
using std::chrono::milliseconds;

TEST(Watchdog, TimingFromTheUnitsTimeout) {
    const auto t = fima::server::watchdogTiming(std::chrono::seconds(20)); // the package's WatchdogSec
    EXPECT_EQ(t.stall_limit, milliseconds(10000));
    EXPECT_EQ(t.tick, milliseconds(1000));
    const auto short_one = fima::server::watchdogTiming(milliseconds(400));
    EXPECT_EQ(short_one.stall_limit, milliseconds(200));
    EXPECT_EQ(short_one.tick, milliseconds(100));
    EXPECT_EQ(fima::server::watchdogTiming(std::chrono::microseconds(1)).tick, milliseconds(1));
}

TEST(Watchdog, PingsWhileAliveStopsInAStallAndSaysEachChangeOnce) {
    auto monitor = fima::server::LivenessMonitor::create(milliseconds(500));
    ASSERT_TRUE(monitor.ok());
    const auto t0 = std::chrono::steady_clock::now();
    auto now = t0;
    bool stalled = false;
    std::uint64_t emitted = 0;
    bool ping_works = true;
    int pings = 0;
    std::vector<std::pair<std::string, bool>> logged;
    Watchdog w(
        *monitor,
        [&] {
            LivenessSample s;
            s.now = now;
            s.capture_heartbeat = stalled ? t0 : now; // the capture loop stopped coming round at t0
            s.last_frame = s.capture_heartbeat;
            s.emitted = stalled ? emitted : ++emitted;
            return std::vector<LivenessSample>{s};
        },
        [&] {
            ++pings;
            return ping_works;
        },
        [&](EventLevel, const std::string& message, bool keep) { logged.emplace_back(message, keep); });

    EXPECT_TRUE(w.tick());
    EXPECT_EQ(pings, 1);
    EXPECT_TRUE(logged.empty());

    stalled = true;
    now = t0 + milliseconds(2000);
    EXPECT_FALSE(w.tick());
    EXPECT_FALSE(w.tick());
    EXPECT_EQ(pings, 1) << "no ping in a stall";
    ASSERT_EQ(logged.size(), 1U) << "the stall said once";
    EXPECT_NE(logged[0].first.find("no more pings"), std::string::npos) << logged[0].first;
    EXPECT_TRUE(logged[0].second);

    stalled = false;
    ping_works = false;
    EXPECT_TRUE(w.tick());
    EXPECT_TRUE(w.tick());
    EXPECT_EQ(pings, 3);
    ASSERT_EQ(logged.size(), 3U) << "recovered once, the failing ping once";
    EXPECT_EQ(logged[1].first, "the reader makes progress again: pinging");
    EXPECT_EQ(logged[2].first, "cannot send WATCHDOG=1 to NOTIFY_SOCKET");
    EXPECT_FALSE(logged[2].second);
}

TEST(Watchdog, OneCameraStalledStopsThePingsAndIsNamed) {
    auto monitor = fima::server::LivenessMonitor::create(milliseconds(500));
    ASSERT_TRUE(monitor.ok());
    const auto t0 = std::chrono::steady_clock::now();
    auto now = t0;
    bool second_stalled = false;
    std::uint64_t emitted = 0;
    int pings = 0;
    std::vector<std::string> logged;
    Watchdog w(
        *monitor,
        [&] {
            std::vector<LivenessSample> cameras(2);
            for (std::size_t k = 0; k < cameras.size(); ++k) {
                LivenessSample& s = cameras[k];
                s.now = now;
                s.capture_heartbeat = now;
                s.last_frame = k == 1 && second_stalled ? t0 : now; // camera 2 says it reads and gives nothing
                s.emitted = ++emitted;
            }
            return cameras;
        },
        [&] {
            ++pings;
            return true;
        },
        [&](EventLevel, const std::string& message, bool) { logged.push_back(message); });
    EXPECT_TRUE(w.tick());
    second_stalled = true;
    now = t0 + milliseconds(2000);
    EXPECT_FALSE(w.tick());
    EXPECT_EQ(pings, 1);
    ASSERT_EQ(logged.size(), 1U);
    EXPECT_EQ(logged[0].rfind("camera 2: the camera is said to deliver", 0), 0U) << logged[0];
}
