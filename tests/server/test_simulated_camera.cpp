#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "core/detect/detector.hpp"
#include "server/camera/simulated_camera.hpp"
#include "tests/server/fake_pacing_clock.hpp"

using namespace fima::server;
using namespace std::chrono_literals;

namespace {

SimulatedCameraOptions unpaced() {
    SimulatedCameraOptions o;
    o.paced = false;
    return o;
}

double meanLevel(const cv::Mat& m) { return cv::mean(m)[0]; }

using fima::server::testing::FakeClock;

} // namespace

TEST(SimulatedCamera, SeesOnlyWhatTheLightLights) {
    SimulatedLight light;
    SimulatedCamera camera(unpaced(), &light);
    ASSERT_TRUE(camera.open().ok());
    auto dark = camera.grab(100ms);
    ASSERT_EQ(dark.status, GrabStatus::Ok);
    EXPECT_EQ(dark.frame.gray.size(), cv::Size(1280, 720));
    EXPECT_LT(meanLevel(dark.frame.gray), 5); // ambient only
    EXPECT_EQ(dark.frame.metadata["light"], 0.0);

    ASSERT_TRUE(light.apply({true, 1.0, false, 0us}).ok());
    auto full = camera.renderAt(0);
    ASSERT_TRUE(light.apply({true, 0.5, false, 0us}).ok());
    auto half = camera.renderAt(0);
    ASSERT_TRUE(light.apply({true, 1.0, true, 500us}).ok()); // half of the 1000 µs exposure lit
    auto strobed = camera.renderAt(0);
    ASSERT_TRUE(full.ok() && half.ok() && strobed.ok());
    const auto lit = [&](const fima::server::Frame& f) { return meanLevel(f.gray) - meanLevel(dark.frame.gray); };
    EXPECT_GT(lit(*full), 20);
    EXPECT_NEAR(lit(*half) / lit(*full), 0.5, 0.05);
    EXPECT_NEAR(lit(*strobed) / lit(*full), 0.5, 0.05);
    EXPECT_EQ(light.pulses(), 1U);

    // Exposure and gain scale it too.
    CameraSettings s;
    s.exposure_us = 500;
    ASSERT_TRUE(camera.apply(s).ok());
    ASSERT_TRUE(light.apply({true, 1.0, false, 0us}).ok());
    auto shorter = camera.renderAt(0);
    ASSERT_TRUE(shorter.ok());
    EXPECT_NEAR(meanLevel(shorter->gray) / meanLevel(full->gray), 0.5, 0.05);
    EXPECT_EQ(shorter->metadata["exposure_us"], 500.0);
}

TEST(SimulatedCamera, TheDetectorReadsTheApproach) {
    SimulatedLight light;
    ASSERT_TRUE(light.apply({true, 1.0, false, 0us}).ok());
    SimulatedCameraOptions o = unpaced();
    SimulatedCamera camera(o, &light);
    ASSERT_TRUE(camera.open().ok());
    fima::detect::Detector detector;
    fima::detect::DetectionResult result;
    for (double t : {0.0, o.path.approach_s / 2, o.path.approach_s}) {
        // An exposure that keeps the white near 200 at this distance (the control loop's job).
        const double d = cv::norm(camera.poseAt(t).translation);
        CameraSettings s;
        s.exposure_us = 1000 * (d / 300) * (d / 300);
        ASSERT_TRUE(camera.apply(s).ok());
        auto f = camera.renderAt(t);
        ASSERT_TRUE(f.ok());
        EXPECT_NEAR(f->metadata["distance_mm"].get<double>(), d, 1e-9);
        detector.detect(f->gray, result);
        ASSERT_EQ(result.patterns.size(), 1U) << "at " << d << " mm";
        const auto& p = result.patterns[0];
        EXPECT_EQ(p.payload, "DAH-pattern");
        EXPECT_EQ(p.found, 0x0F) << "at " << d << " mm";
        const auto& truth = f->metadata["pattern_corners"];
        ASSERT_EQ(truth.size(), 4U);
        for (std::size_t k = 0; k < 4; ++k) {
            EXPECT_NEAR(p.outer[k].x, truth[k][0].get<double>(), 1.0) << "corner " << k << " at " << d << " mm";
            EXPECT_NEAR(p.outer[k].y, truth[k][1].get<double>(), 1.0) << "corner " << k << " at " << d << " mm";
        }
    }
    // The approach comes closer and turns square.
    EXPECT_GT(cv::norm(camera.poseAt(0).translation), 2 * cv::norm(camera.poseAt(o.path.approach_s).translation));
}

TEST(SimulatedCamera, PacedAtItsRate) {
    FakeClock clock;
    clock.now = SteadyClock::time_point(50s);
    SimulatedCameraOptions o;
    o.camera.width = 320;
    o.camera.height = 180;
    o.camera.fx = o.camera.fy = 150;
    o.camera.cx = 159.5;
    o.camera.cy = 89.5;
    o.fps = 50;
    SimulatedCamera camera(o, nullptr, clock.pacing());
    ASSERT_TRUE(camera.open().ok());
    const auto t0 = clock.now;
    for (int i = 0; i < 3; ++i) {
        auto f = camera.grab(1s);
        ASSERT_EQ(f.status, GrabStatus::Ok);
        EXPECT_EQ(f.frame.capture_time, t0 + i * 20ms);
        EXPECT_EQ(f.frame.source_sequence, static_cast<std::uint64_t>(i));
        EXPECT_DOUBLE_EQ(f.frame.metadata["sim_time_s"].get<double>(), i * 0.02);
    }
    EXPECT_EQ(camera.grab(5ms).status, GrabStatus::Timeout); // the next is due 20 ms on
    clock.now += 200ms;                                      // the reader fell behind
    auto late = camera.grab(1s);
    ASSERT_EQ(late.status, GrabStatus::Ok);
    EXPECT_EQ(camera.counters().late, 9U);
    EXPECT_EQ(late.frame.source_sequence, 12U);
    camera.close();
    EXPECT_EQ(camera.grab(1s).status, GrabStatus::Lost);
}

TEST(SimulatedCamera, SettingsAreValidated) {
    SimulatedCameraOptions o;
    EXPECT_TRUE(validate(o).ok());
    o.fps = 0;
    EXPECT_FALSE(validate(o).ok());
    o = {};
    o.camera.k1 = 0.1;
    EXPECT_FALSE(validate(o).ok());
    o = {};
    o.path.far_offset_mm = {900, 0};
    auto out = validate(o);
    ASSERT_FALSE(out.ok());
    EXPECT_NE(out.error().message.find("out of view"), std::string::npos);
    o = {};
    o.path.near_mm = 500; // nearer than far? no: farther
    EXPECT_FALSE(validate(o).ok());
    o = {};
    o.payload = "";
    SimulatedCamera empty(o, nullptr);
    EXPECT_FALSE(empty.open().ok());
    SimulatedCamera camera(SimulatedCameraOptions{}, nullptr);
    CameraSettings s;
    s.gain = 0.5;
    EXPECT_FALSE(camera.apply(s).ok());
    s = {};
    s.width = 640;
    s.height = 360;
    ASSERT_TRUE(camera.apply(s).ok());
    ASSERT_TRUE(camera.open().ok());
    auto f = camera.grab(1s);
    ASSERT_EQ(f.status, GrabStatus::Ok);
    EXPECT_EQ(f.frame.gray.size(), cv::Size(640, 360));
}

// A measurement, not a test of speed: how many 1280x720 frames one core renders per second.
TEST(SimulatedCamera, RenderRateAt1280x720) {
    SimulatedLight light;
    ASSERT_TRUE(light.apply({true, 1.0, false, 0us}).ok());
    SimulatedCamera camera(unpaced(), &light);
    const auto open_start = std::chrono::steady_clock::now();
    ASSERT_TRUE(camera.open().ok());
    const auto open_end = std::chrono::steady_clock::now();
    constexpr int kFrames = 240;
    double checksum = 0;
    for (int i = 0; i < kFrames; ++i) {
        auto f = camera.grab(1s);
        ASSERT_EQ(f.status, GrabStatus::Ok);
        checksum += f.frame.gray.at<std::uint8_t>(360, 640);
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - open_end).count();
    const double open_ms = std::chrono::duration<double, std::milli>(open_end - open_start).count();
    std::printf("simulated camera 1280x720: %.0f frames/s on one thread (%.2f ms a frame), open %.0f ms\n", kFrames / s,
                1000 * s / kFrames, open_ms);
    RecordProperty("fps", std::to_string(kFrames / s));
    EXPECT_GT(checksum, 0);
}
