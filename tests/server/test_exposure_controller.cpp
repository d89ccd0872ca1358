#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <deque>

#include "core/detect/detector.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/light/exposure_controller.hpp"

using namespace fima::server;
using namespace std::chrono_literals;

namespace {

ExposureMeasurement contrastOf(double c) {
    ExposureMeasurement m;
    m.contrast = c;
    m.level = c;
    return m;
}

} // namespace

TEST(ExposureController, LeavesAContrastInBandAlone) {
    const ExposureControlOptions o;
    const ExposureSettings s{700, 0.8};
    const auto d = nextExposure(o, s, contrastOf(o.target_contrast * 1.1));
    EXPECT_FALSE(d.changed);
    EXPECT_EQ(d.settings.exposure_us, 700);
    EXPECT_EQ(d.settings.brightness, 0.8);
    EXPECT_NE(d.reason.find("in band"), std::string::npos);
}

TEST(ExposureController, BrightnessFirstThenExposure) {
    const ExposureControlOptions o;
    // Too dark at the shortest exposure: the light comes up first, damped.
    auto d = nextExposure(o, {o.min_exposure_us, 0.2}, contrastOf(o.target_contrast / 2));
    EXPECT_TRUE(d.changed);
    EXPECT_EQ(d.settings.exposure_us, o.min_exposure_us);
    EXPECT_NEAR(d.settings.brightness, 0.2 * std::pow(2.0, o.damping), 1e-9);
    // At full light, the exposure grows.
    d = nextExposure(o, {1000, 1.0}, contrastOf(o.target_contrast / 2));
    EXPECT_EQ(d.settings.brightness, 1.0);
    EXPECT_NEAR(d.settings.exposure_us, 1000 * std::pow(2.0, o.damping), 1e-6);
    // Too bright: the exposure comes down first, to its minimum, then the light.
    d = nextExposure(o, {1000, 1.0}, contrastOf(o.target_contrast * 4));
    EXPECT_EQ(d.settings.brightness, 1.0);
    EXPECT_LT(d.settings.exposure_us, 1000);
    d = nextExposure(o, {o.min_exposure_us, 1.0}, contrastOf(o.target_contrast * 4));
    EXPECT_EQ(d.settings.exposure_us, o.min_exposure_us);
    EXPECT_LT(d.settings.brightness, 1.0);
}

TEST(ExposureController, LimitsSaturationAndNoPattern) {
    const ExposureControlOptions o;
    auto d = nextExposure(o, {o.max_exposure_us, 1.0}, contrastOf(5));
    EXPECT_TRUE(d.at_limit);
    EXPECT_EQ(d.settings.exposure_us, o.max_exposure_us);
    // Many pixels at 255: down, although the (clipped) contrast looks low.
    ExposureMeasurement sat = contrastOf(40);
    sat.saturated_share = 0.3;
    d = nextExposure(o, {2000, 1.0}, sat);
    EXPECT_LT(d.settings.exposure_us, 2000);
    EXPECT_NE(d.reason.find("saturated"), std::string::npos);
    // Nothing found: the frame's level is steered to its target.
    ExposureMeasurement none;
    none.level = o.target_level / 4;
    d = nextExposure(o, {1000, 1.0}, none);
    EXPECT_GT(d.settings.exposure_us, 1000);
    EXPECT_LE(d.settings.exposure_us / 1000, o.max_step);
    // A dark frame (light off) asks for at most max_step more.
    none.level = 0;
    d = nextExposure(o, {100, 1.0}, none);
    EXPECT_NEAR(d.settings.exposure_us, 100 * o.max_step, 1e-9);
}

TEST(ExposureController, OptionsAreValidated) {
    EXPECT_TRUE(validate(ExposureControlOptions{}).ok());
    ExposureControlOptions o;
    o.damping = 0;
    EXPECT_FALSE(validate(o).ok());
    o = {};
    o.min_exposure_us = 5000;
    EXPECT_FALSE(validate(o).ok());
    o = {};
    o.max_brightness = 1.5;
    EXPECT_FALSE(validate(o).ok());
    o = {};
    o.target_contrast = std::nan("");
    EXPECT_FALSE(validate(o).ok());
    o = {};
    o.contrast_band = 1;
    EXPECT_FALSE(validate(o).ok());
}

// A linear plant whose frames come back two frames after the settings were sent (V4L2 latency):
// the error never changes sign (no overshoot) and the settings settle.
TEST(ExposureController, ConvergesWithoutOvershootDespiteLatency) {
    const ExposureControlOptions o;
    for (double gain : {0.05, 1.0, 30.0}) { // contrast per (µs x brightness): dark to glaring scenes
        ExposureSettings sent{o.min_exposure_us, o.min_brightness};
        std::deque<ExposureSettings> in_flight{sent, sent};
        int sign_changes = 0, changes_after_settling = 0, settled_at = -1;
        double last_error = 0;
        for (int frame = 0; frame < 60; ++frame) {
            const ExposureSettings taken = in_flight.front();
            in_flight.pop_front();
            const double contrast = std::min(250.0, gain * taken.exposure_us * taken.brightness);
            const double error = std::log(contrast / o.target_contrast);
            if (frame > 0 && error * last_error < 0 && std::abs(error) > std::log(1 + o.contrast_band)) ++sign_changes;
            last_error = error;
            const auto d = nextExposure(o, taken, contrastOf(contrast));
            if (settled_at >= 0 && d.changed) ++changes_after_settling;
            if (settled_at < 0 && !d.changed && !d.at_limit) settled_at = frame;
            sent = d.settings;
            in_flight.push_back(sent);
        }
        EXPECT_EQ(sign_changes, 0) << "gain " << gain;
        EXPECT_GE(settled_at, 0) << "gain " << gain;
        EXPECT_LT(settled_at, 40) << "gain " << gain;
        EXPECT_EQ(changes_after_settling, 0) << "gain " << gain;
    }
}

namespace {

// The loop on the simulated camera and light, the detector measuring: frames, contrasts, changes.
struct LoopTrace {
    std::vector<std::optional<double>> contrast;
    std::vector<bool> changed;
    std::vector<bool> saturated; // the controller brought it down whatever its (clipped) contrast
};

LoopTrace runLoop(SimulatedCamera& camera, SimulatedLight& light, ExposureSettings start, int frames,
                  std::optional<double> fixed_time) {
    const ExposureControlOptions o;
    fima::detect::Detector detector;
    fima::detect::DetectionResult result;
    LoopTrace trace;
    ExposureSettings s = start;
    for (int i = 0; i < frames; ++i) {
        CameraSettings cs;
        cs.exposure_us = s.exposure_us;
        EXPECT_TRUE(camera.apply(cs).ok());
        EXPECT_TRUE(light.apply({true, s.brightness, false, 0us}).ok());
        Frame f;
        if (fixed_time) {
            f = std::move(camera.renderAt(*fixed_time).value());
        } else {
            auto g = camera.grab(1s);
            EXPECT_EQ(g.status, GrabStatus::Ok);
            f = std::move(g.frame);
        }
        detector.detect(f.gray, result);
        const ExposureMeasurement m = measureExposure(f.gray, result);
        const ExposureSettings taken{f.metadata["exposure_us"].get<double>(), f.metadata["light"].get<double>()};
        const auto d = nextExposure(o, taken, m);
        trace.contrast.push_back(m.contrast);
        trace.changed.push_back(d.changed);
        trace.saturated.push_back(m.saturated_share > o.max_saturated_share);
        s = d.settings;
    }
    return trace;
}

std::string describe(const LoopTrace& t) {
    std::string s;
    for (std::size_t i = 0; i < t.contrast.size(); ++i) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%s%.0f%s%s", i ? " " : "", t.contrast[i].value_or(-1),
                      t.saturated[i] ? "s" : "", t.changed[i] ? "*" : "");
        s += buf;
    }
    return s;
}

SimulatedCameraOptions loopCamera() {
    SimulatedCameraOptions o;
    o.paced = false;
    return o;
}

} // namespace

TEST(ExposureController, ConvergesOnTheSimulatedCameraFromDarkAndFromGlare) {
    const ExposureControlOptions o;
    SimulatedLight light;
    SimulatedCamera camera(loopCamera(), &light);
    ASSERT_TRUE(camera.open().ok());
    const double far_t = 0, near_t = loopCamera().path.approach_s;
    struct Case {
        const char* name;
        double t;
        ExposureSettings start;
    };
    for (const Case& c : {Case{"far, dark", far_t, {o.min_exposure_us, o.min_brightness}},
                          Case{"near, glaring", near_t, {o.max_exposure_us, 1.0}}}) {
        const LoopTrace trace = runLoop(camera, light, c.start, 24, c.t);
        std::printf("controller, %s: %s\n", c.name, describe(trace).c_str());
        // Settled: the last 8 frames read the pattern within the band and change nothing.
        for (std::size_t i = trace.contrast.size() - 8; i < trace.contrast.size(); ++i) {
            ASSERT_TRUE(trace.contrast[i].has_value()) << c.name << ": " << describe(trace);
            EXPECT_NEAR(*trace.contrast[i] / o.target_contrast, 1.0, o.contrast_band + 0.02) << c.name;
            EXPECT_FALSE(trace.changed[i]) << c.name << ": " << describe(trace);
        }
        // No overshoot: once the pattern is read unsaturated, the contrast approaches the band from one side.
        std::optional<bool> below;
        for (std::size_t i = 0; i < trace.contrast.size(); ++i) {
            const auto& k = trace.contrast[i];
            if (!k || trace.saturated[i] || std::abs(*k / o.target_contrast - 1) <= o.contrast_band) continue;
            const bool b = *k < o.target_contrast;
            if (below) { EXPECT_EQ(*below, b) << c.name << ": " << describe(trace); }
            below = b;
        }
    }
}

TEST(ExposureController, HoldsTheContrastAlongTheApproach) {
    const ExposureControlOptions o;
    SimulatedLight light;
    SimulatedCameraOptions co = loopCamera();
    co.fps = 15; // a whole approach (far -> near -> far) in 90 frames
    co.path.approach_s = 2.5;
    co.path.dwell_s = 0.5;
    SimulatedCamera camera(co, &light);
    ASSERT_TRUE(camera.open().ok());
    const LoopTrace trace = runLoop(camera, light, {1000, 1.0}, 90, std::nullopt);
    std::printf("controller along the approach: %s\n", describe(trace).c_str());
    int read = 0, in_range = 0;
    for (std::size_t i = 5; i < trace.contrast.size(); ++i) {
        if (!trace.contrast[i]) continue;
        ++read;
        in_range += std::abs(*trace.contrast[i] / o.target_contrast - 1) <= 0.35 ? 1 : 0;
    }
    const int frames = static_cast<int>(trace.contrast.size()) - 5;
    EXPECT_EQ(read, frames);
    EXPECT_GE(in_range, frames * 9 / 10) << describe(trace);
}
