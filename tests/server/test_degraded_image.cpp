// The degraded-image alarm (server/pipeline/degraded_image.hpp): rises after a run of poor frames,
// falls after a run of good ones, and takes neither a dark scene the exposure can still brighten
// nor a plain wall for a degraded camera.
#include <gtest/gtest.h>

#include "server/pipeline/degraded_image.hpp"

using namespace fima;
using namespace fima::server;
using namespace std::chrono_literals;

namespace {

FrameEvidence frame(double white, double black, double noise, bool marker = true, bool at_limit = true) {
    FrameEvidence e;
    e.quality.white = white;
    e.quality.black = black;
    e.quality.noise = noise;
    e.marker_in_view = marker;
    e.exposure_at_limit = at_limit;
    return e;
}

const FrameEvidence kGood = frame(180, 20, 3);      // snr 53
const FrameEvidence kNoisy = frame(60, 10, 15);     // snr 3.3: a visible camera in the dark
const FrameEvidence kDark = frame(25, 5, 2, false); // a dead fill light

} // namespace

TEST(DegradedImage, WhyAFrameIsPoor) {
    const DegradedImageOptions o;
    EXPECT_EQ(poorFrameReason(kGood, o), "");
    EXPECT_NE(poorFrameReason(kNoisy, o).find("too noisy"), std::string::npos);
    EXPECT_NE(poorFrameReason(kDark, o).find("too dark"), std::string::npos);
    // Dark but the exposure can still go up: not (yet) degraded.
    EXPECT_EQ(poorFrameReason(frame(25, 5, 2, false, false), o), "");
    // A plain wall (nothing marker-like in view) of little contrast is no alarm.
    EXPECT_EQ(poorFrameReason(frame(60, 45, 3, false), o), "");
    EXPECT_NE(poorFrameReason(frame(60, 45, 3, true), o), "");
}

TEST(DegradedImage, RisesAfterARunOfPoorFramesAndFallsAfterGoodOnes) {
    DegradedImageMonitor m;
    auto t = DegradedImageMonitor::Clock::time_point{} + 1h;
    const auto step = 33ms; // 30 Hz
    for (int i = 0; i < 100; ++i, t += step)
        EXPECT_FALSE(m.update(kGood, t).has_value());
    // 1.9 s of poor frames: not yet.
    int k = 0;
    for (; k * step < 1900ms; ++k, t += step)
        EXPECT_FALSE(m.update(kNoisy, t).has_value()) << k;
    EXPECT_FALSE(m.degraded());
    std::optional<bool> change;
    for (; !change && k < 200; ++k, t += step)
        change = m.update(kNoisy, t);
    ASSERT_TRUE(change.has_value());
    EXPECT_TRUE(*change);
    EXPECT_TRUE(m.degraded());
    EXPECT_NE(m.reason().find("too noisy"), std::string::npos);
    EXPECT_LE(k * step, 2100ms);
    // One good frame in a poor run does not clear it; 2 s of good frames do.
    EXPECT_FALSE(m.update(kGood, t).has_value());
    t += step;
    EXPECT_FALSE(m.update(kNoisy, t).has_value());
    t += step;
    change.reset();
    int good = 0;
    for (; !change && good < 200; ++good, t += step)
        change = m.update(kGood, t);
    ASSERT_TRUE(change.has_value());
    EXPECT_FALSE(*change);
    EXPECT_FALSE(m.degraded());
    EXPECT_GE(good * step, 2000ms);
}

// A poor run interrupted by good frames now and then (a noisy camera that still gives a valid
// pose sometimes) never rises; at a low frame rate it waits for min_frames too.
TEST(DegradedImage, AMixedRunAndTooFewFramesDoNotRaise) {
    DegradedImageMonitor m;
    auto t = DegradedImageMonitor::Clock::time_point{} + 1h;
    for (int i = 0; i < 300; ++i, t += 33ms)
        EXPECT_FALSE(m.update(i % 20 == 0 ? kGood : kNoisy, t).has_value());
    DegradedImageOptions o;
    o.min_frames = 5;
    DegradedImageMonitor slow(o);
    t += 1h;
    for (int i = 0; i < 4; ++i, t += 1s) // 4 frames over 3 s
        EXPECT_FALSE(slow.update(kDark, t).has_value());
    EXPECT_TRUE(slow.update(kDark, t).value_or(false));
}
