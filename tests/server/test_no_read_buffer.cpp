// The no-read image buffer: which frames count, the run rule, the bounds (frames and bytes per
// camera), the copy in a folder and the start from it, and concurrent feeding and reading.
// Times are the frames' capture times: nothing here waits on a clock.
#include <gtest/gtest.h>

#include <atomic>
#include <thread>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "server/pipeline/no_read_buffer.hpp"
#include "tests/support/image_bytes.hpp"
#include "tests/support/sanitizers.hpp"
#include "tests/support/temp_dir.hpp"

using namespace fima;
using namespace fima::server;
namespace fs = std::filesystem;
using fima::testing::TempDir;
using std::chrono::milliseconds;

namespace {

// Frame `seq` of camera `camera`, captured at `ms` milliseconds; noise, so that its PNG has a size.
FrameResult frame(std::uint64_t seq, std::int64_t ms, FrameState state = FrameState::NoRead, int camera = 1,
                  int width = 64) {
    FrameResult r;
    r.stream = "cam" + std::to_string(camera);
    r.camera_number = camera;
    r.sequence = seq;
    r.state = state;
    r.frame.source_id = "test";
    r.frame.capture_time = SteadyClock::time_point(milliseconds(100000 + ms));
    r.frame.wall_time_ns = 1'700'000'000'000'000'000 + ms * 1'000'000;
    r.frame.gray = cv::Mat(width * 9 / 16, width, CV_8UC1);
    cv::RNG rng(seq + 1);
    rng.fill(r.frame.gray, cv::RNG::UNIFORM, 0, 256);
    r.emitted = r.frame.capture_time;
    return r;
}

std::vector<std::uint64_t> sequences(const std::vector<NoReadPtr>& list) {
    std::vector<std::uint64_t> out;
    out.reserve(list.size());
    for (const auto& f : list)
        out.push_back(f->sequence);
    return out;
}

NoReadOptions options(std::size_t frames = 20, milliseconds interval = milliseconds(1000)) {
    NoReadOptions o;
    o.frames = frames;
    o.interval = interval;
    return o;
}

} // namespace

TEST(NoReadReason, SaysWhichFramesFailAndWhy) {
    EXPECT_FALSE(noReadReason(frame(1, 0, FrameState::ValidPose)));
    // A read without intrinsics is all that camera can give.
    EXPECT_FALSE(noReadReason(frame(1, 0, FrameState::Read)));
    auto posed = frame(1, 0, FrameState::Read);
    posed.camera = pose::CameraIntrinsics{};
    posed.poses.resize(1);
    posed.poses[0].pose.status = pose::PoseStatus::HighError;
    const auto bad_pose = noReadReason(posed);
    ASSERT_TRUE(bad_pose);
    EXPECT_EQ(bad_pose->reason, "pose_not_valid");
    EXPECT_NE(bad_pose->detail.find("high_error"), std::string::npos) << bad_pose->detail;

    const auto nothing = noReadReason(frame(1, 0));
    ASSERT_TRUE(nothing);
    EXPECT_EQ(nothing->reason, "no_marker");
    auto some = frame(1, 0);
    some.detection.arucos.resize(2);
    const auto markers = noReadReason(some);
    ASSERT_TRUE(markers);
    EXPECT_EQ(markers->reason, "no_pattern");
    EXPECT_NE(markers->detail.find("2 ArUco"), std::string::npos) << markers->detail;
}

TEST(NoReadRunRule, KeepsTheFirstOfARunThenOnePerInterval) {
    NoReadRunRule rule;
    const auto at = [](std::int64_t ms) { return SteadyClock::time_point(milliseconds(ms)); };
    using K = NoReadRunRule::Keep;
    const milliseconds second(1000);
    EXPECT_EQ(rule.keep("no_marker", at(0), second), K::FirstOfRun);
    EXPECT_EQ(rule.keep("no_marker", at(17), second), K::No);
    EXPECT_EQ(rule.keep("no_marker", at(999), second), K::No);
    EXPECT_EQ(rule.keep("no_marker", at(1000), second), K::Interval);
    EXPECT_EQ(rule.keep("no_marker", at(1500), second), K::No);
    // Another reason is another run; a read ends the run.
    EXPECT_EQ(rule.keep("no_pattern", at(1510), second), K::FirstOfRun);
    EXPECT_EQ(rule.keep("no_pattern", at(1520), second), K::No);
    rule.read();
    EXPECT_EQ(rule.keep("no_pattern", at(1760), second), K::FirstOfRun); // 250 ms after the last kept
    // A read that flickers: a run each frame, kept at most every quarter interval.
    int kept = 0;
    for (int k = 1; k <= 60; ++k) { // one second at 60 fps, every other frame read
        rule.read();
        if (rule.keep(k % 2 == 0 ? "no_pattern" : "no_marker", at(1760 + k * 16), second) != K::No) ++kept;
    }
    EXPECT_EQ(kept, 3) << "kept at 2016, 2272, 2528 ms";
    // A replay starting again: its frames are earlier, and new.
    EXPECT_EQ(rule.keep("no_pattern", at(10), second), K::Interval);
    // Interval 0: every frame.
    EXPECT_EQ(rule.keep("no_pattern", at(11), milliseconds(0)), K::Interval);
}

TEST(NoReadBuffer, ARunAt60FpsDoesNotFillTheBuffer) {
    NoReadBuffer b(options(20));
    // 3 s of no-reads at 60 fps: the first, then one a second.
    for (std::uint64_t i = 0; i < 180; ++i)
        b.offer(frame(i, static_cast<std::int64_t>(i) * 1000 / 60));
    EXPECT_EQ(sequences(b.list(1)), (std::vector<std::uint64_t>{120, 60, 0}));
    const auto s = b.stats();
    EXPECT_EQ(s.failures, 180U);
    EXPECT_EQ(s.kept, 3U);
    EXPECT_EQ(s.skipped_in_run, 177U);
    EXPECT_TRUE(b.list(1).back()->first_of_run);
    EXPECT_FALSE(b.list(1).front()->first_of_run);
}

TEST(NoReadBuffer, ReadsAreNotKeptAndEndTheRun) {
    NoReadBuffer b(options(20));
    EXPECT_TRUE(b.offer(frame(1, 0)));
    EXPECT_FALSE(b.offer(frame(2, 16, FrameState::ValidPose)));
    EXPECT_TRUE(b.offer(frame(3, 300))); // a new run, a quarter interval after the last kept
    EXPECT_FALSE(b.offer(frame(4, 316, FrameState::ValidPose)));
    EXPECT_FALSE(b.offer(frame(5, 333))); // a new run too, but 33 ms after the last kept: a flicker
    EXPECT_EQ(sequences(b.list(1)), (std::vector<std::uint64_t>{3, 1}));
}

TEST(NoReadBuffer, KeepsAtMostNFramesPerCameraNewestFirst) {
    NoReadBuffer b(options(3));
    for (std::uint64_t i = 0; i < 10; ++i) {
        b.offer(frame(2 * i, static_cast<std::int64_t>(i) * 400));
        b.offer(frame(2 * i + 1, static_cast<std::int64_t>(i) * 400 + 200, FrameState::ValidPose));
        b.offer(frame(100 + i, static_cast<std::int64_t>(i) * 400, FrameState::NoRead, 2));
        b.offer(frame(200 + i, static_cast<std::int64_t>(i) * 400 + 200, FrameState::ValidPose, 2));
    }
    EXPECT_EQ(sequences(b.list(1)), (std::vector<std::uint64_t>{18, 16, 14}));
    EXPECT_EQ(sequences(b.list(2)), (std::vector<std::uint64_t>{109, 108, 107}));
    EXPECT_TRUE(b.list(3).empty());
    // Ids grow, and name one frame each.
    const auto list = b.list(1);
    EXPECT_GT(list[0]->id, list[1]->id);
    ASSERT_TRUE(b.find(list[1]->id));
    EXPECT_EQ(b.find(list[1]->id)->sequence, 16U);
    EXPECT_FALSE(b.find(1)); // the first frame left long ago
    EXPECT_EQ(b.clear(2), 3U);
    EXPECT_TRUE(b.list(2).empty());
    EXPECT_EQ(b.list(1).size(), 3U);
    b.setLimits(1, milliseconds(1000));
    EXPECT_EQ(sequences(b.list(1)), (std::vector<std::uint64_t>{18}));
    b.setLimits(0, milliseconds(1000)); // off
    EXPECT_TRUE(b.list(1).empty());
    EXPECT_FALSE(b.offer(frame(50, 5000)));
}

TEST(NoReadBuffer, KeepsWithinItsBytes) {
    NoReadBuffer probe(options(20, milliseconds(0)));
    ASSERT_TRUE(probe.offer(frame(0, 0, FrameState::NoRead, 1, 320)));
    const std::uint64_t one = probe.list(1).front()->bytes();
    ASSERT_GT(one, 1000U);

    auto o = options(20, milliseconds(0));
    o.max_bytes = one * 5 / 2; // room for two such frames
    NoReadBuffer b(o);
    for (std::uint64_t i = 0; i < 6; ++i)
        EXPECT_TRUE(b.offer(frame(i, static_cast<std::int64_t>(i), FrameState::NoRead, 1, 320)));
    EXPECT_EQ(b.list(1).size(), 2U);
    EXPECT_LE(b.bytes(1), o.max_bytes);
    EXPECT_EQ(sequences(b.list(1)), (std::vector<std::uint64_t>{5, 4}));

    o.max_bytes = one / 2; // not even one
    NoReadBuffer small(o);
    EXPECT_FALSE(small.offer(frame(0, 0, FrameState::NoRead, 1, 320)));
    EXPECT_EQ(small.stats().too_large, 1U);
    EXPECT_TRUE(small.list(1).empty());
}

TEST(NoReadBuffer, KeepsTheImageTheThumbnailAndTheOverlayData) {
    NoReadBuffer b(options());
    auto r = frame(7, 0, FrameState::NoRead, 1, 640);
    r.detection.arucos.resize(1);
    r.detection.arucos[0].id = 12;
    r.detection.arucos[0].corners = {cv::Point2f(10, 10), cv::Point2f(40, 10), cv::Point2f(40, 40),
                                     cv::Point2f(10, 40)};
    ASSERT_TRUE(b.offer(r));
    const auto f = b.list(1).front();
    const cv::Mat png =
        cv::imdecode(cv::Mat(1, static_cast<int>(f->png.size()), CV_8U, (void*)f->png.data()), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(png.empty());
    EXPECT_EQ(cv::norm(png, r.frame.gray, cv::NORM_INF), 0); // lossless
    const cv::Mat thumb = cv::imdecode(
        cv::Mat(1, static_cast<int>(f->thumbnail.size()), CV_8U, (void*)f->thumbnail.data()), cv::IMREAD_UNCHANGED);
    EXPECT_EQ(thumb.cols, 192);
    EXPECT_EQ(f->result["sequence"], 7);
    EXPECT_EQ(f->result["reason"], "no_pattern");
    EXPECT_EQ(f->result["id"], f->id);
    EXPECT_EQ(f->result["image"]["width"], 640);
    ASSERT_EQ(f->result["found"]["arucos"].size(), 1U);
    EXPECT_EQ(f->result["found"]["arucos"][0]["id"], 12);
    EXPECT_EQ(f->wall_ns, r.frame.wall_time_ns);
}

TEST(NoReadBuffer, WritesItsFramesToTheFolderAndStartsFromThem) {
    TempDir dir;
    auto o = options(3, milliseconds(0));
    o.directory = dir.folder() / "no-reads";
    std::vector<std::uint64_t> ids;
    {
        NoReadBuffer b(o);
        for (std::uint64_t i = 0; i < 5; ++i)
            ASSERT_TRUE(b.offer(frame(i, static_cast<std::int64_t>(i))));
        EXPECT_EQ(b.stats().written, 5U);
        for (const auto& f : b.list(1))
            ids.push_back(f->id);
    }
    // What the buffer held, no more: the two oldest went with their files.
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(o.directory))
        names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    EXPECT_EQ(names, (std::vector<std::string>{"00000003.json", "00000003.png", "00000004.json", "00000004.png",
                                               "00000005.json", "00000005.png"}));
    dir.write("no-reads/00000009.png.tmp", "half"); // a write a crash interrupted
    // A frame whose image declares 32000 x 32000 pixels (236 bytes, 1 GB to decode): refused
    // before OpenCV allocates, and its files go as an unreadable frame's do.
    fs::copy_file(o.directory / "00000005.json", o.directory / "00000008.json");
    const auto huge = fima::testing::declaredJpeg(32000, 32000);
    dir.write("no-reads/00000008.png", std::string(huge.begin(), huge.end()));
    dir.write("no-reads/notes.txt", "the integrator's");

    NoReadBuffer again(o);
    EXPECT_EQ(again.stats().loaded, 3U);
    std::vector<std::uint64_t> loaded;
    for (const auto& f : again.list(1))
        loaded.push_back(f->id);
    EXPECT_EQ(loaded, ids);
    EXPECT_EQ(sequences(again.list(1)), (std::vector<std::uint64_t>{4, 3, 2}));
    EXPECT_EQ(again.list(1).front()->why.reason, "no_marker");
    EXPECT_FALSE(again.list(1).front()->thumbnail.empty());
    EXPECT_FALSE(fs::exists(o.directory / "00000009.png.tmp"));
    EXPECT_FALSE(fs::exists(o.directory / "00000008.png"));
    EXPECT_FALSE(fs::exists(o.directory / "00000008.json"));
    EXPECT_TRUE(fs::exists(o.directory / "notes.txt")); // not its own: left alone
    // Ids go on after the highest found (the refused frame's 8 among them: no id is given twice);
    // clearing removes the files.
    ASSERT_TRUE(again.offer(frame(9, 100)));
    EXPECT_EQ(again.list(1).front()->id, 9U);
    EXPECT_EQ(again.clear(1), 3U);
    EXPECT_FALSE(fs::exists(o.directory / "00000009.png"));
    EXPECT_FALSE(fs::exists(o.directory / "00000004.json"));
}

TEST(NoReadBuffer, LeavesTheFreeSpaceKeptForTheStore) {
    TempDir dir;
    auto o = options(3, milliseconds(0));
    o.directory = dir.folder();
    o.keep_free_bytes = 1000;
    std::atomic<std::uint64_t> free{1000 + 100}; // less than a frame above what is kept free
    o.free_bytes = [&](const fs::path&) { return std::optional<std::uint64_t>(free.load()); };
    NoReadBuffer b(o);
    EXPECT_TRUE(b.offer(frame(1, 0))); // kept in memory all the same
    EXPECT_EQ(b.stats().written, 0U);
    EXPECT_EQ(b.stats().write_failures, 1U);
    EXPECT_NE(b.stats().last_error.find("kept free"), std::string::npos) << b.stats().last_error;
    EXPECT_FALSE(fs::exists(dir.folder() / "00000001.png"));
    free = std::uint64_t{1} << 30;
    EXPECT_TRUE(b.offer(frame(2, 10)));
    EXPECT_EQ(b.stats().written, 1U);
    EXPECT_TRUE(fs::exists(dir.folder() / "00000002.png"));
}

TEST(NoReadBuffer, FedFromTheBus) {
    ResultBus bus;
    NoReadBuffer b(options(5, milliseconds(0)));
    b.start(bus);
    for (std::uint64_t i = 0; i < 3; ++i) {
        auto r = std::make_shared<FrameResult>(frame(i, static_cast<std::int64_t>(i) * 100));
        bus.onResult(r);
        b.sync(); // the bus queue holds four: one at a time, none lost
    }
    bus.onResult(std::make_shared<FrameResult>(frame(3, 300, FrameState::ValidPose)));
    b.sync();
    b.stop();
    EXPECT_EQ(sequences(b.list(1)), (std::vector<std::uint64_t>{2, 1, 0}));
    EXPECT_EQ(b.stats().seen, 4U);
}

// Feeding (two cameras, each from its own thread as the bus's thread would) while others list,
// fetch, clear and change the limits: the bounds hold at every moment (and ThreadSanitizer sees
// no race, fima_tsan_tests).
TEST(NoReadBuffer, ConcurrentFeedAndRead) {
#if FIMA_TEST_TSAN
    // OpenCV's parallel_for_ (the thumbnail's resize) synchronises inside uninstrumented
    // libraries, where ThreadSanitizer sees only races: under it, OpenCV runs on the calling thread.
    cv::setNumThreads(0);
#endif
    TempDir dir;
    auto o = options(4, milliseconds(0));
    o.directory = dir.folder();
    NoReadBuffer b(o);
    std::atomic<bool> feeding{true};
    std::atomic<int> violations{0};
    std::vector<std::thread> feeders;
    for (int camera = 1; camera <= 2; ++camera) {
        feeders.emplace_back([&, camera] {
            for (std::uint64_t i = 0; i < 150; ++i)
                b.offer(frame(i, static_cast<std::int64_t>(i), i % 7 == 0 ? FrameState::ValidPose : FrameState::NoRead,
                              camera));
        });
    }
    std::thread reader([&] {
        while (feeding) {
            for (int camera = 1; camera <= 2; ++camera) {
                const auto list = b.list(camera);
                if (list.size() > 4) ++violations;
                for (const auto& f : list) {
                    const auto again = b.find(f->id);
                    if (again && again->camera != camera) ++violations;
                    if (f->png.empty()) ++violations;
                }
            }
        }
    });
    std::thread clearer([&] {
        for (int i = 0; feeding; ++i) {
            if (i % 50 == 0) b.clear(2);
            if (i % 70 == 0) b.setLimits(i % 140 == 0 ? 2 : 4, milliseconds(0));
            std::this_thread::yield();
        }
    });
    for (auto& t : feeders)
        t.join();
    feeding = false;
    reader.join();
    clearer.join();
    EXPECT_EQ(violations, 0);
    // Every file there is a frame held: none left behind by a clear racing a write.
    std::size_t held = b.list(1).size() + b.list(2).size();
    std::size_t files = 0;
    for (const auto& e : fs::directory_iterator(dir.folder()))
        files += e.path().extension() == ".png" ? 1 : 0;
    EXPECT_EQ(files, held);
    EXPECT_GT(b.stats().kept, 0U);
}
