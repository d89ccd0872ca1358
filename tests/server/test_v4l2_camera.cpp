#include <gtest/gtest.h>

#include <algorithm>
#include <thread>

#include "server/camera/v4l2_camera.hpp"
#include "server/light/simulated_light.hpp"
#include "tests/server/fake_v4l2_device.hpp"

using namespace fima::server;
using fima::server::testing::FakeV4l2Device;
using fima::server::testing::FakeV4l2State;
using namespace std::chrono_literals;

namespace {

struct Rig {
    std::shared_ptr<FakeV4l2State> state = std::make_shared<FakeV4l2State>();
    std::unique_ptr<V4l2Camera> camera;
    explicit Rig(V4l2Options o = {}) { camera = make(std::move(o)); }
    std::unique_ptr<V4l2Camera> make(V4l2Options o) {
        return std::make_unique<V4l2Camera>(std::move(o), std::make_unique<FakeV4l2Device>(state));
    }
    [[nodiscard]] int count(const std::string& call) const {
        return static_cast<int>(std::count(state->calls.begin(), state->calls.end(), call));
    }
    [[nodiscard]] bool called(const std::string& prefix) const {
        return std::any_of(state->calls.begin(), state->calls.end(),
                           [&](const std::string& c) { return c.rfind(prefix, 0) == 0; });
    }
};

V4l2Options small() {
    V4l2Options o;
    o.width = 64;
    o.height = 48;
    o.fps = 30;
    return o;
}

std::string ctrl(std::uint32_t id, int value) {
    return "S_CTRL " + std::to_string(id - V4L2_CID_BASE) + "=" + std::to_string(value);
}

} // namespace

TEST(V4l2Camera, OpensInTheDocumentedOrderAndStreams) {
    Rig rig(small());
    rig.state->line_padding = 16;
    ASSERT_TRUE(rig.camera->open().ok());
    const std::vector<std::string> expected{"open", "QUERYCAP", "S_FMT", "S_PARM", "REQBUFS 4", "STREAMON"};
    std::vector<std::string> seen;
    for (const auto& c : rig.state->calls) {
        if (std::find(expected.begin(), expected.end(), c) != expected.end()) seen.push_back(c);
    }
    EXPECT_EQ(seen, expected);
    // GREY is preferred over the YUYV the device lists first.
    EXPECT_EQ(rig.state->pixelformat, V4L2_PIX_FMT_GREY);
    EXPECT_EQ(rig.camera->layout().bytes_per_line, 64U + 16U);
    EXPECT_EQ(rig.state->mapped, 4U);

    rig.state->pending_frames = 2;
    auto a = rig.camera->grab(100ms);
    ASSERT_EQ(a.status, GrabStatus::Ok) << a.error;
    EXPECT_EQ(a.frame.gray.size(), cv::Size(64, 48));
    EXPECT_EQ(a.frame.gray.at<std::uint8_t>(5, 7), 12); // the fake's ramp x + y + sequence
    auto b = rig.camera->grab(100ms);
    ASSERT_EQ(b.status, GrabStatus::Ok);
    EXPECT_EQ(b.frame.gray.at<std::uint8_t>(5, 7), 13);
    EXPECT_EQ(b.frame.source_sequence, 1U);
    EXPECT_EQ(b.frame.metadata["pixel_format"], "GREY");
    EXPECT_EQ(rig.camera->grab(10ms).status, GrabStatus::Timeout);

    rig.camera->close();
    EXPECT_EQ(rig.state->mapped, 0U);
    EXPECT_EQ(rig.state->open_fds, 0);
    EXPECT_TRUE(rig.called("REQBUFS 0"));
}

TEST(V4l2Camera, TakesWhatTheDeviceGivesAndSaysSo) {
    V4l2Options o;
    o.width = 1920;
    o.height = 1080;
    o.fps = 60;
    o.formats = {PixelFormat::Yuyv};
    Rig rig(o);
    ASSERT_TRUE(rig.camera->open().ok());
    const CameraSettings s = rig.camera->current();
    EXPECT_EQ(s.width, 1280);
    EXPECT_EQ(s.height, 720);
    EXPECT_EQ(s.fps, 30.0);
    rig.state->pending_frames = 1;
    auto f = rig.camera->grab(100ms);
    ASSERT_EQ(f.status, GrabStatus::Ok);
    EXPECT_EQ(f.frame.gray.size(), cv::Size(1280, 720));
}

TEST(V4l2Camera, ClearErrorsForWhatTheDeviceCannotDo) {
    {
        V4l2Options o = small();
        o.formats = {PixelFormat::Y10};
        Rig rig(o);
        auto s = rig.camera->open();
        ASSERT_FALSE(s.ok());
        EXPECT_NE(s.error().message.find("YUYV, GREY"), std::string::npos) << s.error().message;
        EXPECT_FALSE(rig.camera->isOpen());
        EXPECT_EQ(rig.state->open_fds, 0);
    }
    {
        Rig rig(small());
        rig.state->capabilities = V4L2_CAP_STREAMING; // a metadata node
        auto s = rig.camera->open();
        ASSERT_FALSE(s.ok());
        EXPECT_NE(s.error().message.find("cannot capture"), std::string::npos);
    }
    {
        V4l2Options o = small();
        o.exposure_us = 900000; // the fake allows 100 µs .. 500 ms
        Rig rig(o);
        auto s = rig.camera->open();
        ASSERT_FALSE(s.ok());
        EXPECT_NE(s.error().message.find("outside the camera's range"), std::string::npos) << s.error().message;
        EXPECT_EQ(rig.state->open_fds, 0);
    }
    {
        V4l2Options o = small();
        o.device = "/dev/video7";
        Rig rig(o);
        auto s = rig.camera->open();
        ASSERT_FALSE(s.ok());
        EXPECT_NE(s.error().message.find("no camera at /dev/video7"), std::string::npos);
    }
    V4l2Options bad = small();
    bad.fps = 0;
    EXPECT_FALSE(validate(bad).ok());
    bad = small();
    bad.device = "v4l/by-path/x";
    EXPECT_FALSE(validate(bad).ok());
    bad = small();
    bad.gain = -1;
    EXPECT_FALSE(validate(bad).ok());
}

TEST(V4l2Camera, ByPathNamesResolveUnderDevV4l) {
    EXPECT_EQ(resolveDevicePath("pci-0000:00:14.0-usb-0:1:1.0-video-index0"),
              "/dev/v4l/by-path/pci-0000:00:14.0-usb-0:1:1.0-video-index0");
    EXPECT_EQ(resolveDevicePath("/dev/video2"), "/dev/video2");
    V4l2Options o = small();
    o.device = "platform-usb-video-index0";
    Rig rig(o);
    rig.state->path = "/dev/v4l/by-path/platform-usb-video-index0";
    EXPECT_TRUE(rig.camera->open().ok());
}

TEST(V4l2Camera, ManualExposureAndGainAtOpenAndWhileStreaming) {
    V4l2Options o = small();
    o.exposure_us = 2000;
    o.gain = 30;
    Rig rig(o);
    ASSERT_TRUE(rig.camera->open().ok());
    EXPECT_TRUE(rig.called(ctrl(V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL)));
    EXPECT_EQ(rig.state->controls[V4L2_CID_EXPOSURE_ABSOLUTE].value, 20); // 100 µs units
    EXPECT_EQ(rig.state->controls[V4L2_CID_GAIN].value, 30);
    EXPECT_EQ(rig.camera->current().exposure_us, 2000.0);

    CameraSettings s;
    s.exposure_us = 5040; // rounded to the device's 100 µs steps
    ASSERT_TRUE(rig.camera->apply(s).ok());
    EXPECT_EQ(rig.state->controls[V4L2_CID_EXPOSURE_ABSOLUTE].value, 50);
    EXPECT_EQ(rig.camera->current().exposure_us, 5000.0);
    EXPECT_EQ(rig.count("STREAMON"), 1); // no restart for a control
    s = {};
    s.gain = 1000;
    auto refused = rig.camera->apply(s);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("gain"), std::string::npos);
    EXPECT_EQ(rig.state->controls[V4L2_CID_GAIN].value, 30);

    rig.state->pending_frames = 1;
    auto f = rig.camera->grab(100ms);
    ASSERT_EQ(f.status, GrabStatus::Ok);
    EXPECT_EQ(f.frame.metadata["exposure_us"], 5000.0);
    EXPECT_EQ(f.frame.metadata["gain"], 30.0);

    s = {};
    s.width = 32;
    s.height = 24;
    ASSERT_TRUE(rig.camera->apply(s).ok()); // a new size restarts the stream
    EXPECT_EQ(rig.count("STREAMON"), 2);
    EXPECT_EQ(rig.camera->current().width, 32);
}

TEST(V4l2Camera, BufferTimestampsAreTheCaptureTime) {
    V4l2Options o = small();
    o.exposure_us = 2000;
    Rig rig(o);
    ASSERT_TRUE(rig.camera->open().ok());
    rig.state->pending_frames = 3;
    auto soe = rig.camera->grab(100ms);
    ASSERT_EQ(soe.status, GrabStatus::Ok);
    EXPECT_EQ(soe.frame.capture_time, rig.state->timestamps.back());
    EXPECT_EQ(soe.frame.metadata["timestamp_source"], "start_of_exposure");

    rig.state->timestamp_flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | V4L2_BUF_FLAG_TSTAMP_SRC_EOF;
    auto eof = rig.camera->grab(100ms);
    ASSERT_EQ(eof.status, GrabStatus::Ok);
    EXPECT_EQ(eof.frame.capture_time, rig.state->timestamps.back() - 2000us);
    EXPECT_EQ(eof.frame.metadata["timestamp_source"], "end_of_frame_minus_exposure");

    rig.state->timestamp_flags = V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN;
    const auto before = SteadyClock::now();
    auto unknown = rig.camera->grab(100ms);
    const auto after = SteadyClock::now();
    ASSERT_EQ(unknown.status, GrabStatus::Ok);
    EXPECT_GE(unknown.frame.capture_time, before);
    EXPECT_LE(unknown.frame.capture_time, after);
    EXPECT_EQ(unknown.frame.metadata["timestamp_source"], "arrival");
}

TEST(V4l2Camera, CorruptBuffersAreSkippedAndSequenceGapsCounted) {
    Rig rig(small());
    ASSERT_TRUE(rig.camera->open().ok());
    rig.state->pending_frames = 3;
    rig.state->corrupt_next = 2;
    auto f = rig.camera->grab(100ms);
    ASSERT_EQ(f.status, GrabStatus::Ok);
    EXPECT_NE(f.error.find("skipped frame 0"), std::string::npos) << f.error;
    EXPECT_NE(f.error.find("skipped frame 1"), std::string::npos);
    EXPECT_EQ(f.skipped, 2U); // for the owner's counters and events
    EXPECT_EQ(rig.camera->counters().corrupt, 2U);
    EXPECT_EQ(f.frame.source_sequence, 0U);

    rig.state->sequence_step = 3; // the driver lost two frames between each
    rig.state->pending_frames = 2;
    ASSERT_EQ(rig.camera->grab(100ms).status, GrabStatus::Ok);
    ASSERT_EQ(rig.camera->grab(100ms).status, GrabStatus::Ok);
    EXPECT_EQ(rig.camera->counters().dropped, 2U);

    // A JPEG stream whose frame is garbage: skipped, not a crash.
    V4l2Options o = small();
    o.formats = {PixelFormat::Mjpeg};
    Rig mj(o);
    mj.state->formats = {V4L2_PIX_FMT_MJPEG};
    mj.state->fill = [](std::uint8_t* p, std::size_t n, std::uint32_t) {
        std::fill(p, p + n, std::uint8_t{0xAB});
        p[0] = 0xFF;
        p[1] = 0xD8;
        return n / 2;
    };
    ASSERT_TRUE(mj.camera->open().ok());
    mj.state->pending_frames = 1;
    auto g = mj.camera->grab(50ms);
    EXPECT_EQ(g.status, GrabStatus::Timeout);
    EXPECT_NE(g.error.find("skipped frame 0"), std::string::npos) << g.error;
    EXPECT_EQ(g.skipped, 1U);
    EXPECT_EQ(mj.camera->counters().corrupt, 1U);
}

// A camera that streams and gives no usable frame (a stuck driver, only corrupt buffers) is a
// lost camera after no_frame_timeout (at least three frame periods), not "ready" for ever; the
// owner reopens it, and it counts from the new STREAMON.
TEST(V4l2Camera, ACameraThatDeliversNothingIsLostAfterTheNoFrameTimeout) {
    V4l2Options o = small();
    o.no_frame_timeout = 50ms; // 3 frame periods at 30 fps: 100 ms
    Rig rig(o);
    ASSERT_TRUE(rig.camera->open().ok());
    EXPECT_EQ(rig.camera->grab(10ms).status, GrabStatus::Timeout);
    std::this_thread::sleep_for(60ms);
    EXPECT_EQ(rig.camera->grab(10ms).status, GrabStatus::Timeout); // 60 ms: under three periods
    std::this_thread::sleep_for(60ms);
    const GrabResult silent = rig.camera->grab(10ms);
    ASSERT_EQ(silent.status, GrabStatus::Lost);
    EXPECT_NE(silent.error.find("no usable frame for 0.1 s (the driver delivers none)"), std::string::npos)
        << silent.error;
    EXPECT_EQ(rig.camera->counters().lost, 1U);
    rig.camera->close();

    ASSERT_TRUE(rig.camera->open().ok());
    rig.state->pending_frames = 10'000'000;
    rig.state->corrupt_next = 10'000'000; // only corrupt buffers, as fast as they are taken
    GrabResult r;
    std::uint32_t skipped = 0;
    for (int i = 0; i < 100 && r.status != GrabStatus::Lost; ++i) {
        r = rig.camera->grab(20ms);
        skipped += r.skipped;
        if (r.status != GrabStatus::Lost) { EXPECT_EQ(r.status, GrabStatus::Timeout); }
    }
    ASSERT_EQ(r.status, GrabStatus::Lost);
    EXPECT_NE(r.error.find("no usable frame for"), std::string::npos) << r.error;
    EXPECT_NE(r.error.find("the driver flagged the buffer as corrupt"), std::string::npos) << r.error;
    EXPECT_GT(skipped, 0U);
    EXPECT_EQ(skipped, rig.camera->counters().corrupt);
    rig.camera->close();

    // A good frame in time keeps it open.
    ASSERT_TRUE(rig.camera->open().ok());
    rig.state->corrupt_next = 0;
    for (int i = 0; i < 4; ++i) {
        rig.state->pending_frames = 1;
        EXPECT_EQ(rig.camera->grab(10ms).status, GrabStatus::Ok) << i;
        std::this_thread::sleep_for(40ms);
    }
}

TEST(V4l2Camera, RecoversFromUnplugAndReplug) {
    V4l2Options o = small();
    o.exposure_us = 3000;
    Rig rig(o);
    ASSERT_TRUE(rig.camera->open().ok());
    rig.state->pending_frames = 1;
    ASSERT_EQ(rig.camera->grab(100ms).status, GrabStatus::Ok);

    rig.state->present = false; // unplugged
    auto lost = rig.camera->grab(100ms);
    ASSERT_EQ(lost.status, GrabStatus::Lost);
    EXPECT_FALSE(lost.error.empty());
    EXPECT_EQ(rig.camera->counters().lost, 1U);
    rig.camera->close();
    EXPECT_EQ(rig.state->mapped, 0U);
    EXPECT_EQ(rig.state->open_fds, 0);
    auto absent = rig.camera->open();
    ASSERT_FALSE(absent.ok());
    EXPECT_NE(absent.error().message.find("no camera"), std::string::npos);

    rig.state->present = true; // plugged back in; the driver forgot our settings
    rig.state->controls[V4L2_CID_EXPOSURE_ABSOLUTE].value = 100;
    ASSERT_TRUE(rig.camera->open().ok());
    EXPECT_EQ(rig.state->controls[V4L2_CID_EXPOSURE_ABSOLUTE].value, 30);
    rig.state->pending_frames = 1;
    auto back = rig.camera->grab(100ms);
    ASSERT_EQ(back.status, GrabStatus::Ok);
    EXPECT_EQ(back.frame.source_sequence, 1U); // our count goes on
    EXPECT_EQ(rig.state->opens, 2);
}

TEST(V4l2Camera, FrameSyncEventsStrobeTheLight) {
    SimulatedLight light;
    ASSERT_TRUE(light.apply({true, 1.0, true, 500us}).ok());
    V4l2Options o = small();
    o.frame_sync_light = &light;
    Rig rig(o);
    rig.state->frame_sync_events = true;
    ASSERT_TRUE(rig.camera->open().ok());
    EXPECT_TRUE(rig.camera->frameSyncEvents());
    rig.state->pending_events = 2;
    rig.state->pending_frames = 1;
    ASSERT_EQ(rig.camera->grab(100ms).status, GrabStatus::Ok);
    EXPECT_EQ(light.pulses(), 2U);

    Rig plain(o); // a driver without the event (UVC): opens all the same
    ASSERT_TRUE(plain.camera->open().ok());
    EXPECT_FALSE(plain.camera->frameSyncEvents());
}

TEST(V4l2Camera, GainInDbSetsTheGainControlAtOpenAndLive) {
    V4l2Options o = small();
    o.gain_db = 3;
    o.gain_units_per_db = 2; // the fake's gain control: 0..100, so 0.5 dB per unit
    Rig rig(o);
    rig.state->controls[V4L2_CID_GAIN].minimum = 10;
    ASSERT_TRUE(rig.camera->open().ok());
    EXPECT_TRUE(rig.camera->gainControl());
    EXPECT_EQ(rig.state->controls[V4L2_CID_GAIN].value, 10 + 6); // dB above the control's minimum
    EXPECT_DOUBLE_EQ(*rig.camera->current().gain_db, 3.0);

    CameraSettings s;
    s.gain_db = 12.5;
    ASSERT_TRUE(rig.camera->apply(s).ok());
    EXPECT_EQ(rig.state->controls[V4L2_CID_GAIN].value, 10 + 25);
    EXPECT_TRUE(rig.called(ctrl(V4L2_CID_GAIN, 35)));
    EXPECT_EQ(rig.count("STREAMON"), 1); // a control, no restart
    rig.state->pending_frames = 1;
    auto f = rig.camera->grab(100ms);
    ASSERT_EQ(f.status, GrabStatus::Ok);
    EXPECT_EQ(f.frame.metadata["gain_db"], 12.5);

    s.gain_db = 49; // past the setting's 48 dB
    EXPECT_FALSE(rig.camera->apply(s).ok());
    s.gain_db = 48; // 96 units above 10: past the device's 100
    auto refused = rig.camera->apply(s);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("outside the camera's range"), std::string::npos) << refused.error().message;
    EXPECT_EQ(rig.state->controls[V4L2_CID_GAIN].value, 35);
}

TEST(V4l2Camera, ADeviceWithoutAGainControlOpensAndRefusesTheGainClearly) {
    V4l2Options o = small();
    o.gain_db = 6;
    Rig rig(o);
    rig.state->controls.erase(V4L2_CID_GAIN);
    ASSERT_TRUE(rig.camera->open().ok()); // the stored gain must not keep the camera from opening
    EXPECT_FALSE(rig.camera->gainControl());
    EXPECT_FALSE(rig.camera->current().gain_db);
    CameraSettings s;
    s.gain_db = 12;
    auto refused = rig.camera->apply(s);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("has no gain control"), std::string::npos) << refused.error().message;
    s = {};
    s.exposure_us = 1000; // the rest still applies
    EXPECT_TRUE(rig.camera->apply(s).ok());
}

// A new size or rate while streaming: on the open descriptor, STREAMOFF and the buffers freed
// before S_FMT (a driver refuses S_FMT while streaming), then S_PARM, new buffers, STREAMON;
// frames of the new size follow.
TEST(V4l2Camera, ANewSizeAndRateRestartStreamingOnTheOpenDevice) {
    Rig rig(small());
    ASSERT_TRUE(rig.camera->open().ok());
    rig.state->calls.clear();
    CameraSettings s;
    s.width = 640;
    s.height = 480;
    s.fps = 15;
    ASSERT_TRUE(rig.camera->apply(s).ok());
    const std::vector<std::string> expected{"STREAMOFF", "REQBUFS 0", "S_FMT", "S_PARM", "REQBUFS 4", "STREAMON"};
    std::vector<std::string> seen;
    for (const auto& c : rig.state->calls) {
        if (std::find(expected.begin(), expected.end(), c) != expected.end()) seen.push_back(c);
    }
    EXPECT_EQ(seen, expected);
    EXPECT_EQ(rig.count("open"), 0) << "the device was reopened";
    EXPECT_EQ(rig.count("close"), 0);
    EXPECT_EQ(rig.state->mapped, 4U);
    EXPECT_EQ(rig.state->fps, 15U);
    EXPECT_EQ(rig.camera->current().width, 640);
    EXPECT_EQ(rig.camera->current().fps, 15.0);
    rig.state->pending_frames = 1;
    auto f = rig.camera->grab(100ms);
    ASSERT_EQ(f.status, GrabStatus::Ok) << f.error;
    EXPECT_EQ(f.frame.gray.size(), cv::Size(640, 480));
}

// A size or rate the device does not take is refused with a message naming both, and the
// previous format streams again; settings the device did take are not blamed on it.
TEST(V4l2Camera, ASizeOrRateTheDeviceRefusesKeepsThePreviousFormat) {
    Rig rig(small());
    ASSERT_TRUE(rig.camera->open().ok());
    CameraSettings s;
    s.width = 1920; // the fake's largest is 1280x720
    s.height = 1080;
    auto refused = rig.camera->apply(s);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("cannot capture 1920x1080"), std::string::npos) << refused.error().message;
    EXPECT_NE(refused.error().message.find("1280x720"), std::string::npos) << refused.error().message;
    EXPECT_TRUE(rig.camera->isOpen());
    EXPECT_EQ(rig.camera->current().width, 64);
    EXPECT_EQ(rig.state->width, 64U);
    EXPECT_TRUE(rig.state->streaming);
    rig.state->pending_frames = 1;
    auto f = rig.camera->grab(100ms);
    ASSERT_EQ(f.status, GrabStatus::Ok) << f.error;
    EXPECT_EQ(f.frame.gray.size(), cv::Size(64, 48));

    s = {};
    s.fps = 60; // the fake's fastest is 30
    refused = rig.camera->apply(s);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("cannot capture 64x48 at 60 fps"), std::string::npos)
        << refused.error().message;
    EXPECT_EQ(rig.state->fps, 30U);
    EXPECT_EQ(rig.camera->current().fps, 30.0);
    EXPECT_TRUE(rig.state->streaming);

    // The same size again restarts nothing; a width alone is checked, not the rate it kept.
    rig.state->calls.clear();
    s = {};
    s.width = 64;
    ASSERT_TRUE(rig.camera->apply(s).ok());
    EXPECT_EQ(rig.count("STREAMOFF"), 0);
    s.width = 32;
    ASSERT_TRUE(rig.camera->apply(s).ok());
    EXPECT_EQ(rig.camera->current().width, 32);
}

// When even the previous format cannot stream again, the camera is closed: the owner's loop
// reopens it as after an unplug.
TEST(V4l2Camera, AFailedRestartClosesTheCameraForTheOwnerToReopen) {
    Rig rig(small());
    ASSERT_TRUE(rig.camera->open().ok());
    rig.state->formats = {V4L2_PIX_FMT_RGB24}; // the device now offers nothing asked for
    CameraSettings s;
    s.width = 32;
    s.height = 24;
    auto refused = rig.camera->apply(s);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("the camera is reopened"), std::string::npos) << refused.error().message;
    EXPECT_FALSE(rig.camera->isOpen());
    EXPECT_EQ(rig.state->open_fds, 0);
    EXPECT_EQ(rig.state->mapped, 0U);
}
