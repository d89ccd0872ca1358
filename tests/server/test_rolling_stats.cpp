#include <gtest/gtest.h>

#include "server/pipeline/rolling_stats.hpp"

using fima::server::RollingStats;
using fima::server::SteadyClock;
using namespace std::chrono_literals;

TEST(RollingStats, PercentilesOfTheLastSamples) {
    RollingStats s(100);
    EXPECT_EQ(s.percentile(0.5), 0);
    const auto t0 = SteadyClock::now();
    for (int i = 1; i <= 250; ++i)
        s.add(i, t0 + i * 1ms);
    EXPECT_EQ(s.size(), 100U); // only the last 100 (151..250) are kept
    EXPECT_EQ(s.percentile(0), 151);
    EXPECT_EQ(s.percentile(1), 250);
    EXPECT_NEAR(s.percentile(0.5), 200, 1);
    EXPECT_NEAR(s.percentile(0.99), 249, 1);
}

TEST(RollingStats, RateOverTheWindow) {
    RollingStats s(1000, 2s);
    const auto t0 = SteadyClock::now();
    for (int i = 0; i < 300; ++i) // 60 Hz for 5 s
        s.add(0, t0 + i * 16667us);
    const auto now = t0 + 300 * 16667us;
    EXPECT_NEAR(s.ratePerSecond(now), 60, 1.0);
    EXPECT_EQ(s.ratePerSecond(now + 10s), 0);
    // A ring smaller than the window's events still measures the rate.
    RollingStats small(16, 2s);
    for (int i = 0; i < 300; ++i)
        small.add(0, t0 + i * 16667us);
    EXPECT_NEAR(small.ratePerSecond(t0 + 299 * 16667us), 60, 1.0);
}
