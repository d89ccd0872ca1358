// server/service/capture_loop: the capture thread in process, with the simulated camera (frames,
// live settings, formats, the light switch) and with a scripted source for what a real camera
// does to it (a loss and its reopen, skipped frames, a replay's end, a device too busy to answer).
#include <gtest/gtest.h>

#include <atomic>
#include <deque>
#include <mutex>
#include <thread>
#include <vector>

#include "server/camera/simulated_camera.hpp"
#include "server/light/simulated_light.hpp"
#include "server/service/capture_loop.hpp"

namespace {

using namespace fima::server;
using namespace std::chrono_literals;
using fima::Done;
using fima::ioError;
using fima::Status;

// Waits up to 10 s for `done` (the loop runs on its own thread).
template <typename F>
bool eventually(F done) {
    const auto deadline = std::chrono::steady_clock::now() + 10s;
    while (!done()) {
        if (std::chrono::steady_clock::now() > deadline) return false;
        std::this_thread::sleep_for(5ms);
    }
    return true;
}

// What the loop's hooks saw, from any thread.
struct Seen {
    std::mutex mutex;
    std::vector<std::pair<EventLevel, std::string>> events;
    std::vector<SettingMap> applied;
    std::atomic<int> frames{0}, drains{0}, flag_changes{0}, format_changes{0}, skip_changes{0}, ended{0};
    std::atomic<int> last_width{0};

    CaptureLoopHooks hooks() {
        CaptureLoopHooks h;
        h.submit = [this](const Frame& f) {
            last_width = f.gray.cols;
            ++frames;
        };
        h.drain = [this] { ++drains; };
        h.flags_changed = [this] { ++flag_changes; };
        h.format_changed = [this] { ++format_changes; };
        h.frames_skipped = [this] { ++skip_changes; };
        h.ended = [this] { ++ended; };
        h.settings_applied = [this](const SettingMap& m) {
            const std::lock_guard lock(mutex);
            applied.push_back(m);
        };
        h.log = [this](EventLevel level, const std::string&, const std::string& message) {
            const std::lock_guard lock(mutex);
            events.emplace_back(level, message);
        };
        return h;
    }
    int count(EventLevel level, const std::string& part) {
        const std::lock_guard lock(mutex);
        int n = 0;
        for (const auto& [l, m] : events)
            n += l == level && m.find(part) != std::string::npos ? 1 : 0;
        return n;
    }
};

std::unique_ptr<SimulatedCamera> fastCamera(SimulatedLight* light = nullptr) {
    SimulatedCameraOptions o;
    o.paced = false;
    o.camera.width = 320; // small frames: quick to render
    o.camera.height = 240;
    o.camera.fx = 150;
    o.camera.fy = 150;
    o.camera.cx = 159.5;
    o.camera.cy = 119.5;
    return std::make_unique<SimulatedCamera>(o, light);
}

CaptureSettings manualSettings() {
    CaptureSettings s = defaultCaptureSettings();
    s.auto_exposure = false;
    s.width = 320;
    s.height = 240;
    return s;
}

// A source that answers grabs from a script (then times out), thread-safe for the test to feed.
class ScriptedSource final : public FrameSource {
  public:
    [[nodiscard]] std::string id() const override { return "scripted"; }
    [[nodiscard]] Status open() override {
        ++opens;
        if (refuse_open) return ioError("no such device");
        open_ = true;
        return Done{};
    }
    void close() override { open_ = false; }
    [[nodiscard]] bool isOpen() const override { return open_; }
    [[nodiscard]] GrabResult grab(std::chrono::milliseconds timeout) override {
        if (busy_for.count() > 0) std::this_thread::sleep_for(busy_for);
        const std::lock_guard lock(mutex_);
        if (script_.empty()) {
            std::this_thread::sleep_for(std::min(timeout, std::chrono::milliseconds(5)));
            return {};
        }
        GrabResult g = std::move(script_.front());
        script_.pop_front();
        return g;
    }
    [[nodiscard]] Status apply(const CameraSettings&) override { return Done{}; }
    [[nodiscard]] CameraSettings current() const override {
        CameraSettings s;
        s.width = 64;
        s.height = 48;
        s.fps = 30;
        return s;
    }
    void push(GrabResult g) {
        const std::lock_guard lock(mutex_);
        script_.push_back(std::move(g));
    }
    void pushFrame() {
        GrabResult g;
        g.status = GrabStatus::Ok;
        g.frame.gray = cv::Mat(48, 64, CV_8UC1, cv::Scalar(128));
        push(std::move(g));
    }
    [[nodiscard]] bool drained() {
        const std::lock_guard lock(mutex_);
        return script_.empty();
    }

    std::atomic<int> opens{0};
    std::atomic<bool> refuse_open{false};
    std::chrono::milliseconds busy_for{0};

  private:
    std::atomic<bool> open_{false};
    std::mutex mutex_;
    std::deque<GrabResult> script_;
};

GrabResult status(GrabStatus s, std::string error = {}, std::uint32_t skipped = 0) {
    GrabResult g;
    g.status = s;
    g.error = std::move(error);
    g.skipped = skipped;
    return g;
}

TEST(CaptureLoop, ReadsTheSimulatedCameraAndReportsItsFormat) {
    Seen seen;
    CaptureLoop loop(fastCamera(), nullptr, {}, seen.hooks());
    EXPECT_EQ(loop.id(), "simulated");
    EXPECT_EQ(loop.state(), CaptureState::Lost); // not opened yet
    loop.open(manualSettings());
    EXPECT_TRUE(loop.cameraOk());
    ASSERT_TRUE(loop.imageSize().has_value());
    EXPECT_EQ(*loop.imageSize(), cv::Size(320, 240));
    EXPECT_EQ(loop.format().width, 320);
    EXPECT_TRUE(loop.controlled());
    const auto before = loop.heartbeat();
    loop.start();
    ASSERT_TRUE(eventually([&] { return seen.frames >= 5; }));
    EXPECT_EQ(loop.state(), CaptureState::Reading);
    EXPECT_EQ(loop.frameSize(), cv::Size(320, 240));
    EXPECT_GT(loop.heartbeat(), before);
    EXPECT_GE(loop.lastFrame(), before);
    loop.stop();
    const int frames = seen.frames;
    std::this_thread::sleep_for(50ms);
    EXPECT_EQ(seen.frames, frames); // joined: no frame after stop()
    EXPECT_EQ(seen.count(EventLevel::Error, ""), 0);
}

TEST(CaptureLoop, LiveSettingsApplyBetweenTwoGrabsAndAreHandedOn) {
    Seen seen;
    CaptureLoop loop(fastCamera(), nullptr, {}, seen.hooks());
    loop.open(manualSettings());
    loop.start();
    loop.queueSettings({{"camera.exposure_us", 4321}, {"pose.max_rms_px", 2.5}});
    ASSERT_TRUE(eventually([&] { return loop.exposureUs() == 4321; }));
    ASSERT_TRUE(eventually([&] {
        const std::lock_guard lock(seen.mutex);
        return !seen.applied.empty();
    }));
    loop.stop();
    const std::lock_guard lock(seen.mutex);
    ASSERT_EQ(seen.applied.size(), 1U); // both in one round, in one map
    EXPECT_EQ(seen.applied[0].size(), 2U);
}

TEST(CaptureLoop, AFormatIsAppliedOnTheCaptureThreadWhileTheCallerWaits) {
    Seen seen;
    CaptureLoop loop(fastCamera(), nullptr, {}, seen.hooks());
    loop.open(manualSettings());
    loop.start();
    ASSERT_TRUE(eventually([&] { return seen.frames >= 1; }));
    auto note = loop.changeFormat(640, 480, 30);
    ASSERT_TRUE(note.ok()) << note.error().message;
    EXPECT_EQ(*note, ""); // applied, nothing to add
    EXPECT_EQ(loop.format().width, 640);
    EXPECT_EQ(loop.format().height, 480);
    EXPECT_GE(seen.format_changes, 1); // the intrinsics follow
    ASSERT_TRUE(eventually([&] { return seen.last_width == 640; }));
    EXPECT_EQ(seen.count(EventLevel::Info, "format now 640x480 at 30 fps"), 1);
    // A format the camera refuses: the old one stays, and the caller is told why.
    auto refused = loop.changeFormat(640, 480, -1); // a rate the camera cannot take
    EXPECT_FALSE(refused.ok());
    EXPECT_EQ(loop.format().width, 640);
    EXPECT_EQ(seen.count(EventLevel::Warning, "refused, the previous one is kept"), 1);
    loop.stop();
    // After the capture ended: said, not waited for.
    auto late = loop.changeFormat(320, 240, 30);
    ASSERT_TRUE(late.ok());
    EXPECT_NE(late->find("the capture has ended"), std::string::npos);
}

TEST(CaptureLoop, AReplayKeepsItsFormatAndTakesNoControl) {
    Seen seen;
    CaptureLoopOptions o;
    o.replay = true;
    auto source = std::make_unique<ScriptedSource>();
    CaptureLoop loop(std::move(source), nullptr, o, seen.hooks());
    loop.open(manualSettings());
    EXPECT_FALSE(loop.controlled());
    EXPECT_TRUE(loop.exposureAtLimit()); // no exposure loop: a dark image is not its to fix
    auto note = loop.changeFormat(640, 480, 30);
    ASSERT_TRUE(note.ok());
    EXPECT_NE(note->find("replay"), std::string::npos);
}

TEST(CaptureLoop, AFormatTheCameraDoesNotAnswerInTimeIsAbandoned) {
    Seen seen;
    CaptureLoopOptions o;
    o.format_timeout = 30ms;
    auto source = std::make_unique<ScriptedSource>();
    source->busy_for = 300ms; // each grab holds the thread
    CaptureLoop loop(std::move(source), nullptr, o, seen.hooks());
    loop.open(manualSettings());
    loop.start();
    std::this_thread::sleep_for(20ms); // inside a grab
    auto answer = loop.changeFormat(320, 240, 30);
    ASSERT_FALSE(answer.ok());
    EXPECT_NE(answer.error().message.find("did not answer"), std::string::npos);
    std::this_thread::sleep_for(400ms);
    loop.stop();
    EXPECT_EQ(seen.count(EventLevel::Info, "format now"), 0); // abandoned: not applied later
}

TEST(CaptureLoop, ALostCameraIsSaidOnceReopenedAndSaidBack) {
    Seen seen;
    CaptureLoopOptions o;
    o.reopen_interval = 20ms;
    auto owned = std::make_unique<ScriptedSource>();
    ScriptedSource& source = *owned;
    CaptureLoop loop(std::move(owned), nullptr, o, seen.hooks());
    loop.open(manualSettings());
    source.pushFrame();
    source.push(status(GrabStatus::Lost, "VIDIOC_DQBUF: No such device"));
    source.refuse_open = true;
    loop.start();
    ASSERT_TRUE(eventually([&] { return source.opens >= 3; })); // the first, then retries
    EXPECT_EQ(loop.state(), CaptureState::Lost);
    EXPECT_FALSE(loop.cameraOk());
    EXPECT_EQ(loop.problem(), "no such device"); // the last error
    EXPECT_EQ(seen.count(EventLevel::Error, "scripted lost: VIDIOC_DQBUF"), 1);
    const int changes = seen.flag_changes;
    EXPECT_GE(changes, 1);
    source.refuse_open = false;
    source.pushFrame();
    ASSERT_TRUE(eventually([&] { return loop.cameraOk(); }));
    EXPECT_EQ(seen.count(EventLevel::Info, "scripted is back"), 1);
    EXPECT_GT(seen.flag_changes, changes);
    EXPECT_GE(seen.format_changes, 1); // a reopened device may answer another size
    loop.stop();
}

TEST(CaptureLoop, SkippedFramesAreCountedAndSaidAtMostOncePerInterval) {
    Seen seen;
    CaptureLoopOptions o;
    o.skip_report_interval = 1h;
    auto owned = std::make_unique<ScriptedSource>();
    ScriptedSource& source = *owned;
    CaptureLoop loop(std::move(owned), nullptr, o, seen.hooks());
    loop.open(manualSettings());
    EXPECT_TRUE(loop.lastSkipped().is_null());
    source.push(status(GrabStatus::Timeout, "skipped frame 3: truncated", 2));
    source.push(status(GrabStatus::Timeout, "skipped frame 9: corrupt", 1));
    loop.start();
    ASSERT_TRUE(eventually([&] { return loop.skippedFrames() == 3; }));
    ASSERT_TRUE(eventually([&] { return source.drained(); }));
    loop.stop();
    EXPECT_EQ(seen.skip_changes, 2);
    EXPECT_EQ(seen.count(EventLevel::Warning, "2 frames skipped (2 since start), the last: skipped frame 3"), 1);
    EXPECT_EQ(seen.count(EventLevel::Warning, "skipped"), 1); // the second waits for the interval
    EXPECT_EQ(loop.lastSkipped().value("what", ""), "skipped frame 9: corrupt");
}

TEST(CaptureLoop, AReplaysEndFinishesAfterEveryFrameHasItsResult) {
    Seen seen;
    CaptureLoopOptions o;
    o.replay = true;
    auto owned = std::make_unique<ScriptedSource>();
    ScriptedSource& source = *owned;
    CaptureLoop loop(std::move(owned), nullptr, o, seen.hooks());
    loop.open(manualSettings());
    source.pushFrame();
    source.push(status(GrabStatus::EndOfStream));
    loop.start();
    ASSERT_TRUE(eventually([&] { return loop.finished(); }));
    EXPECT_EQ(loop.state(), CaptureState::Finished);
    EXPECT_EQ(seen.frames, 1);
    EXPECT_EQ(seen.drains, 1);
    EXPECT_EQ(seen.ended, 0);
    EXPECT_EQ(seen.count(EventLevel::Info, "end of the replay: no more results"), 1);
    const auto round = loop.heartbeat();
    ASSERT_TRUE(eventually([&] { return loop.heartbeat() > round; })); // it still comes round
    loop.stop();
}

TEST(CaptureLoop, WithExitAtEndAReplaysEndEndsTheLoop) {
    Seen seen;
    CaptureLoopOptions o;
    o.replay = true;
    o.exit_at_end = true;
    auto owned = std::make_unique<ScriptedSource>();
    ScriptedSource& source = *owned;
    CaptureLoop loop(std::move(owned), nullptr, o, seen.hooks());
    loop.open(manualSettings());
    source.push(status(GrabStatus::EndOfStream));
    loop.start();
    ASSERT_TRUE(eventually([&] { return seen.ended == 1; }));
    EXPECT_EQ(seen.drains, 1);
    EXPECT_TRUE(loop.finished());
    loop.stop();
}

TEST(CaptureLoop, TheModbusLightSwitchReachesTheLight) {
    Seen seen;
    SimulatedLight light;
    CaptureLoop loop(fastCamera(&light), &light, {}, seen.hooks());
    CaptureSettings s = manualSettings();
    s.light_mode = LightMode::On;
    s.brightness = 0.8;
    loop.open(s);
    EXPECT_TRUE(light.state().enabled);
    loop.start();
    loop.setLightOn(false);
    EXPECT_FALSE(loop.lightOn());
    ASSERT_TRUE(eventually([&] { return !light.state().enabled; }));
    loop.setLightOn(true);
    ASSERT_TRUE(eventually([&] { return light.state().enabled; }));
    loop.stop();
}

} // namespace
