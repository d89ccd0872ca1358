// The capture thread's control of camera and light (server/light/capture_control.hpp): stored
// settings applied live to the simulated camera and light (and a GPIO light's strobe), and the
// exposure loop, which moves the exposure in auto mode and leaves it alone in manual mode.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>

#include <opencv2/core.hpp>

#include "server/camera/simulated_camera.hpp"
#include "server/camera/v4l2_camera.hpp"
#include "server/light/capture_control.hpp"
#include "server/light/gpio_light.hpp"
#include "tests/server/fake_gpio_line.hpp"
#include "tests/server/fake_v4l2_device.hpp"

using namespace fima::server;
using namespace std::chrono_literals;
using nlohmann::json;

namespace {

SimulatedCameraOptions unpaced() {
    SimulatedCameraOptions o;
    o.paced = false;
    return o;
}

struct Rig {
    SimulatedLight light;
    SimulatedCamera camera{unpaced(), &light};
    CaptureControl control{camera, &light, ExposureControlOptions{}};

    // Grabs `frames` frames and runs the loop on each (as the service's capture thread does,
    // without the detector: the frames' grey level is the measure).
    void loop(int frames) {
        for (int i = 0; i < frames; ++i) {
            auto g = camera.grab(1s);
            ASSERT_EQ(g.status, GrabStatus::Ok);
            static_cast<void>(control.onMeasured(measureExposure(g.frame.gray, {})));
        }
    }
};

CaptureSettings dim(bool auto_exposure) {
    CaptureSettings s = defaultCaptureSettings();
    s.exposure_us = 100; // far too dark for the loop's target level
    s.auto_exposure = auto_exposure;
    s.light_mode = LightMode::On;
    s.brightness = 0.5;
    return s;
}

} // namespace

TEST(CaptureControl, ManualExposureSurvivesTheLoop) {
    Rig rig;
    ASSERT_TRUE(rig.camera.open().ok());
    ASSERT_TRUE(rig.control.start(dim(false)).empty());
    rig.loop(8);
    EXPECT_EQ(*rig.camera.current().exposure_us, 100.0);
    EXPECT_EQ(rig.light.state().brightness, 0.5);
    EXPECT_FALSE(rig.control.onMeasured({}));

    // A new exposure set in manual mode stays too.
    ASSERT_TRUE(rig.control.apply({{"camera.exposure_us", 1234}}).empty());
    rig.loop(8);
    EXPECT_EQ(*rig.camera.current().exposure_us, 1234.0);
    EXPECT_EQ(rig.control.exposure().exposure_us, 1234.0);
}

TEST(CaptureControl, AutoExposureMovesItAndManualGoesBackToTheStoredValue) {
    Rig rig;
    ASSERT_TRUE(rig.camera.open().ok());
    ASSERT_TRUE(rig.control.start(dim(true)).empty());
    rig.loop(8);
    const double moved = *rig.camera.current().exposure_us * rig.light.state().brightness;
    EXPECT_GT(moved, 3 * 100 * 0.5) << "the loop should have brightened a dark frame";

    ASSERT_TRUE(rig.control.apply({{"camera.exposure_mode", "manual"}}).empty());
    EXPECT_EQ(*rig.camera.current().exposure_us, 100.0);
    EXPECT_EQ(rig.light.state().brightness, 0.5);
    rig.loop(4);
    EXPECT_EQ(*rig.camera.current().exposure_us, 100.0);

    ASSERT_TRUE(rig.control.apply({{"camera.exposure_mode", "auto"}}).empty());
    rig.loop(4);
    EXPECT_GT(*rig.camera.current().exposure_us * rig.light.state().brightness, 100 * 0.5);
}

TEST(CaptureControl, GainAppliesLiveAndScalesSignalAndNoise) {
    Rig rig;
    ASSERT_TRUE(rig.camera.open().ok());
    CaptureSettings s = dim(false);
    s.exposure_us = 200;
    ASSERT_TRUE(rig.control.start(s).empty());
    auto a0 = rig.camera.renderAt(1);
    auto b0 = rig.camera.renderAt(1);
    ASSERT_TRUE(rig.control.apply({{"camera.gain_db", 12.0}}).empty()); // x 3.98
    EXPECT_NEAR(*rig.camera.current().gain, 3.98, 0.01);
    EXPECT_NEAR(*rig.camera.current().gain_db, 12.0, 1e-9);
    auto a1 = rig.camera.renderAt(1);
    auto b1 = rig.camera.renderAt(1);
    ASSERT_TRUE(a0.ok() && b0.ok() && a1.ok() && b1.ok());
    EXPECT_EQ(a1->metadata["gain"], *rig.camera.current().gain);
    // The signal: the mean level; the noise: the spread of the difference of two renders of the
    // same instant (the scene cancels, the noise does not).
    const double signal = cv::mean(a1->gray)[0] / cv::mean(a0->gray)[0];
    EXPECT_NEAR(signal, 3.98, 0.4);
    cv::Mat d0, d1;
    cv::subtract(a0->gray, b0->gray, d0, cv::noArray(), CV_32F);
    cv::subtract(a1->gray, b1->gray, d1, cv::noArray(), CV_32F);
    cv::Scalar m0, sd0, m1, sd1;
    cv::meanStdDev(d0, m0, sd0);
    cv::meanStdDev(d1, m1, sd1);
    EXPECT_NEAR(sd1[0] / sd0[0], 3.98, 0.6);
}

TEST(CaptureControl, LightModeAndStrobeApplyLive) {
    Rig rig;
    ASSERT_TRUE(rig.camera.open().ok());
    CaptureSettings s = dim(false);
    s.exposure_us = 2000;
    s.brightness = 1.0;
    ASSERT_TRUE(rig.control.start(s).empty());
    EXPECT_FALSE(rig.light.state().strobe);
    EXPECT_EQ(rig.light.illumination(2000us), 1.0);

    ASSERT_TRUE(rig.control.apply({{"light.mode", "strobe"}, {"light.strobe_us", 500}}).empty());
    EXPECT_TRUE(rig.light.state().enabled);
    EXPECT_TRUE(rig.light.state().strobe);
    EXPECT_EQ(rig.light.state().strobe_width, 500us);
    EXPECT_EQ(rig.light.illumination(2000us), 0.25); // lit a quarter of the exposure
    const auto pulses = rig.light.pulses();
    rig.loop(3);
    EXPECT_EQ(rig.light.pulses(), pulses + 3); // one pulse per exposure

    ASSERT_TRUE(rig.control.apply({{"light.mode", "off"}}).empty());
    EXPECT_FALSE(rig.light.state().enabled);
    ASSERT_TRUE(rig.control.apply({{"light.mode", "on"}}).empty());
    EXPECT_TRUE(rig.light.state().enabled);
    EXPECT_FALSE(rig.light.state().strobe);
    rig.control.setLightOn(false); // the Modbus switch wins
    EXPECT_FALSE(rig.light.state().enabled);

    // Refused whole, nothing changed.
    EXPECT_FALSE(rig.control.apply({{"light.mode", "blink"}}).empty());
    EXPECT_FALSE(rig.control.apply({{"camera.exposure_mode", "sometimes"}}).empty());
    EXPECT_EQ(rig.control.settings().light_mode, LightMode::On);
    EXPECT_FALSE(rig.control.settings().auto_exposure);
}

using fima::server::testing::FakeLine;
using fima::server::testing::LineLog;

TEST(CaptureControl, AGpioLightStrobedPulsesOnlyDuringExposures) {
    auto log = std::make_shared<LineLog>();
    GpioLight light(std::make_unique<FakeLine>(log));
    SimulatedCamera camera(unpaced(), nullptr);
    CaptureControl control(camera, &light, ExposureControlOptions{});
    CaptureSettings s = defaultCaptureSettings();
    s.auto_exposure = false;
    s.brightness = 1.0; // a GPIO line cannot dim
    s.light_mode = LightMode::On;
    ASSERT_TRUE(control.start(s).empty());
    ASSERT_TRUE(control.apply({{"light.mode", "strobe"}, {"light.strobe_us", 300}}).empty());
    EXPECT_TRUE(light.state().strobe);
    light.onExposureStart(); // what a camera with frame-sync events calls
    ASSERT_TRUE(log->waitFor(4));
    const std::lock_guard lock(log->mutex);
    const std::vector<bool> expected{true, false, true, false}; // steady on; strobe: low, a pulse, low
    EXPECT_EQ(log->levels, expected);
}

// camera.width, camera.height and camera.fps apply live: the next frames have the new size; the
// same format again changes nothing; a bad value is refused by name.
TEST(CaptureControl, ANewFormatAppliesLiveToTheSimulatedCamera) {
    Rig rig;
    ASSERT_TRUE(rig.camera.open().ok());
    ASSERT_TRUE(rig.control.start(dim(false)).empty());
    ASSERT_TRUE(rig.control.apply({{"camera.width", 640}, {"camera.height", 360}, {"camera.fps", 30}}).empty());
    auto g = rig.camera.grab(1s);
    ASSERT_EQ(g.status, GrabStatus::Ok);
    EXPECT_EQ(g.frame.gray.size(), cv::Size(640, 360));
    EXPECT_EQ(rig.control.settings().width, 640);
    EXPECT_EQ(rig.control.settings().fps, 30.0);
    EXPECT_EQ(*rig.camera.current().fps, 30.0);
    // The simulated camera's model is scaled: its intrinsics fit the new size.
    EXPECT_NEAR(rig.camera.model().cx, 319.5, 1e-9);
    const auto problems = rig.control.apply({{"camera.width", 100}});
    ASSERT_EQ(problems.size(), 1U);
    EXPECT_NE(problems[0].find("camera.width"), std::string::npos) << problems[0];
    EXPECT_EQ(rig.control.settings().width, 640);
}

// A V4L2 camera that refuses the format: a message, the previous format streams on, and
// settings() keeps it (so that the same request later is tried again).
TEST(CaptureControl, AFormatTheCameraRefusesKeepsThePreviousOne) {
    auto state = std::make_shared<fima::server::testing::FakeV4l2State>();
    V4l2Options o;
    o.width = 640;
    o.height = 480;
    o.fps = 30;
    V4l2Camera camera(o, std::make_unique<fima::server::testing::FakeV4l2Device>(state));
    ASSERT_TRUE(camera.open().ok());
    CaptureControl control(camera, nullptr, ExposureControlOptions{});
    CaptureSettings s = defaultCaptureSettings();
    s.width = 640;
    s.height = 480;
    s.fps = 30;
    static_cast<void>(control.start(s));
    auto refused = control.applyFormat(1920, 1080, 30);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("cannot capture 1920x1080"), std::string::npos) << refused.error().message;
    EXPECT_EQ(control.settings().width, 640);
    EXPECT_EQ(state->width, 640U);
    EXPECT_TRUE(state->streaming);
    ASSERT_TRUE(control.applyFormat(320, 240, 15).ok());
    EXPECT_EQ(state->width, 320U);
    EXPECT_EQ(state->fps, 15U);
    // Through apply(): the format already in use is not applied again.
    state->calls.clear();
    EXPECT_TRUE(control.apply({{"camera.width", 320}, {"camera.height", 240}, {"camera.fps", 15}}).empty());
    EXPECT_TRUE(std::find(state->calls.begin(), state->calls.end(), "STREAMOFF") == state->calls.end());
}
