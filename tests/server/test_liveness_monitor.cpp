#include <gtest/gtest.h>

#include "server/supervision/liveness_monitor.hpp"

using fima::server::CaptureState;
using fima::server::LivenessMonitor;
using fima::server::LivenessSample;
using namespace std::chrono_literals;

namespace {

struct Clock {
    std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
    // A sample at t0 + at, with the capture loop's last round at t0 + heartbeat.
    [[nodiscard]] LivenessSample at(std::chrono::milliseconds at, std::chrono::milliseconds heartbeat,
                                    std::uint64_t emitted, std::size_t pending) const {
        LivenessSample s;
        s.now = t0 + at;
        s.capture_heartbeat = t0 + heartbeat;
        s.last_frame = t0 + heartbeat; // frames flow as the loop comes round, unless a test says otherwise
        s.emitted = emitted;
        s.pending = pending;
        return s;
    }
};

LivenessMonitor monitor(std::chrono::milliseconds limit) {
    auto m = LivenessMonitor::create(limit);
    EXPECT_TRUE(m.ok());
    return *m;
}

} // namespace

TEST(LivenessMonitor, RefusesAStallLimitThatIsNotPositive) {
    EXPECT_FALSE(LivenessMonitor::create(0ms).ok());
    EXPECT_FALSE(LivenessMonitor::create(-5ms).ok());
    EXPECT_TRUE(LivenessMonitor::create(1ms).ok());
}

TEST(LivenessMonitor, AliveWhileFramesAreEmitted) {
    const Clock c;
    auto m = monitor(1000ms);
    for (int i = 0; i < 20; ++i) {
        const auto v = m.check(c.at(i * 500ms, i * 500ms - 50ms, static_cast<std::uint64_t>(30 * i), 2));
        EXPECT_TRUE(v.alive) << i << ": " << v.reason;
        EXPECT_TRUE(v.reason.empty());
    }
}

TEST(LivenessMonitor, ACaptureLoopSilentPastTheLimitIsAStall) {
    const Clock c;
    auto m = monitor(1000ms);
    EXPECT_TRUE(m.check(c.at(0ms, 0ms, 0, 0)).alive);
    EXPECT_TRUE(m.check(c.at(1000ms, 0ms, 0, 0)).alive); // exactly the limit: still alive
    const auto v = m.check(c.at(1500ms, 0ms, 0, 0));
    EXPECT_FALSE(v.alive);
    EXPECT_EQ(v.reason, "the capture loop has not run for 1.5 s");
    // It comes round again: alive again.
    EXPECT_TRUE(m.check(c.at(1600ms, 1550ms, 0, 0)).alive);
}

// Issue 20: a replay that ended made the capture thread exit, and the check took "ended" as
// healthy for ever. Now only a loop that comes round counts, whatever the state.
TEST(LivenessMonitor, AFinishedReplayIsAliveOnlyWhileItsLoopComesRound) {
    const Clock c;
    auto m = monitor(1000ms);
    auto s = c.at(60000ms, 59900ms, 100, 0);
    s.capture = CaptureState::Finished; // the end of a replay: no frame for a minute, on purpose
    s.last_frame = c.t0;
    EXPECT_TRUE(m.check(s).alive) << m.check(s).reason;
    s = c.at(62000ms, 60000ms, 100, 0); // the thread gone: its loop no longer comes round
    s.capture = CaptureState::Finished;
    const auto v = m.check(s);
    EXPECT_FALSE(v.alive);
    EXPECT_EQ(v.reason, "the capture loop has not run for 2.0 s");
}

// Frames must flow while the reader says it reads (Modbus ready): a camera that is "open" and
// gives nothing is a stall; a lost camera, retried with the fault bit, is not.
TEST(LivenessMonitor, ReadingWithoutFramesIsAStallALostCameraIsNot) {
    const Clock c;
    auto m = monitor(1000ms);
    auto s = c.at(5000ms, 4950ms, 10, 0);
    s.last_frame = c.t0 + 4000ms; // 1.0 s: the limit
    EXPECT_TRUE(m.check(s).alive);
    s = c.at(5500ms, 5450ms, 10, 0);
    s.last_frame = c.t0 + 4000ms; // 1.5 s without a frame
    auto v = m.check(s);
    EXPECT_FALSE(v.alive);
    EXPECT_EQ(v.reason, "the camera is said to deliver and has given no frame for 1.5 s");
    s.capture = CaptureState::Lost;
    EXPECT_TRUE(m.check(s).alive) << m.check(s).reason;
    s = c.at(9000ms, 8950ms, 10, 0);
    s.capture = CaptureState::Lost;
    s.last_frame = c.t0 + 4000ms;
    EXPECT_TRUE(m.check(s).alive);
    s.capture = CaptureState::Reading; // back, with a frame
    s.last_frame = c.t0 + 8990ms;
    EXPECT_TRUE(m.check(s).alive);
}

TEST(LivenessMonitor, APipelineHoldingFramesWithoutEmittingIsAStall) {
    const Clock c;
    auto m = monitor(1000ms);
    EXPECT_TRUE(m.check(c.at(0ms, 0ms, 10, 4)).alive);
    EXPECT_TRUE(m.check(c.at(600ms, 590ms, 10, 4)).alive);  // 0.6 s without a result
    EXPECT_TRUE(m.check(c.at(1000ms, 990ms, 10, 4)).alive); // 1.0 s: the limit
    const auto v = m.check(c.at(1200ms, 1190ms, 10, 4));    // 1.2 s
    EXPECT_FALSE(v.alive);
    EXPECT_EQ(v.reason, "the pipeline holds 4 frames and has emitted none for 1.2 s");
    EXPECT_TRUE(m.check(c.at(1300ms, 1290ms, 11, 4)).alive); // a result: progress again
    EXPECT_TRUE(m.check(c.at(2200ms, 2190ms, 11, 4)).alive); // 0.9 s since that result
    EXPECT_FALSE(m.check(c.at(2400ms, 2390ms, 11, 4)).alive);
}

TEST(LivenessMonitor, AnEmptyPipelineIsIdleNotStalled) {
    // A missing camera: the capture loop retries (and comes round), nothing reaches the pipeline.
    const Clock c;
    auto m = monitor(1000ms);
    for (int i = 0; i < 10; ++i)
        EXPECT_TRUE(m.check(c.at(i * 700ms, i * 700ms - 100ms, 5, 0)).alive) << i;
    // Frames arrive (the stall clock runs from the last idle sample, 6.3 s), a result comes out,
    // then they stick: a stall a second after that result.
    EXPECT_TRUE(m.check(c.at(7000ms, 6900ms, 5, 3)).alive);
    EXPECT_TRUE(m.check(c.at(7200ms, 7100ms, 6, 3)).alive);
    EXPECT_TRUE(m.check(c.at(8100ms, 8000ms, 6, 3)).alive);
    EXPECT_FALSE(m.check(c.at(8300ms, 8200ms, 6, 3)).alive);
}

TEST(LivenessMonitor, BothStallsAtOnceNameTheCaptureLoop) {
    const Clock c;
    auto m = monitor(100ms);
    EXPECT_TRUE(m.check(c.at(0ms, 0ms, 1, 1)).alive);
    const auto v = m.check(c.at(5000ms, 0ms, 1, 1));
    EXPECT_FALSE(v.alive);
    EXPECT_EQ(v.reason, "the capture loop has not run for 5.0 s");
}
