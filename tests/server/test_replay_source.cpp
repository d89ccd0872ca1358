#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "server/camera/replay_source.hpp"
#include "tests/server/fake_pacing_clock.hpp"
#include "tests/support/image_bytes.hpp"
#include "tests/support/temp_dir.hpp"

using namespace fima::server;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

namespace {

using fima::testing::TempDir;

using fima::server::testing::FakeClock;

void writeFrames(const TempDir& dir, int n) {
    for (int i = 0; i < n; ++i) {
        char name[32];
        std::snprintf(name, sizeof name, "frame-%06d.png", i);
        cv::imwrite((dir.folder() / name).string(), cv::Mat(24, 32, CV_8UC1, cv::Scalar(10 * (i + 1))));
    }
}

} // namespace

TEST(ReplaySource, FolderInNameOrderSkippingCorruptFiles) {
    TempDir dir;
    writeFrames(dir, 4);
    dir.write("frame-000001.png", "this is not a PNG"); // overwrite one with garbage
    dir.write("notes.txt", "ignored");
    cv::imwrite((dir.folder() / "frame-000004.png").string(), cv::Mat(24, 32, CV_16UC1, cv::Scalar(257 * 50)));
    ReplaySource replay({dir.folder(), false, 30, false});
    ASSERT_TRUE(replay.open().ok());
    EXPECT_EQ(replay.frameCount(), 5U);
    std::vector<int> levels;
    std::string errors;
    std::uint32_t skipped = 0;
    for (;;) {
        auto r = replay.grab(100ms);
        errors += r.error;
        skipped += r.skipped;
        if (r.status == GrabStatus::EndOfStream) break;
        ASSERT_EQ(r.status, GrabStatus::Ok);
        ASSERT_EQ(r.frame.gray.type(), CV_8UC1);
        levels.push_back(r.frame.gray.at<std::uint8_t>(0, 0));
        EXPECT_EQ(r.frame.source_sequence, levels.size() - 1);
    }
    EXPECT_EQ(levels, (std::vector<int>{10, 30, 40, 50}));
    EXPECT_NE(errors.find("frame-000001.png"), std::string::npos) << errors;
    EXPECT_EQ(replay.counters().skipped, 1U);
    EXPECT_EQ(skipped, 1U); // told to the owner with the next frame, for its counters and events
    EXPECT_EQ(replay.counters().frames, 4U);
}

// Many corrupt files before a good one: the grab result counts them all, names the first few.
TEST(ReplaySource, ManySkippedFilesAreCountedAndTheFirstNamed) {
    TempDir dir;
    writeFrames(dir, 7);
    for (int i = 0; i < 6; ++i)
        dir.write("frame-00000" + std::to_string(i) + ".png", i % 2 == 0 ? "garbage" : "\x89PNG\r\n");
    ReplaySource replay({dir.folder(), false, 30, false});
    ASSERT_TRUE(replay.open().ok());
    const GrabResult r = replay.grab(100ms);
    ASSERT_EQ(r.status, GrabStatus::Ok) << r.error;
    EXPECT_EQ(r.skipped, 6U);
    EXPECT_NE(r.error.find("skipped frame-000000.png"), std::string::npos) << r.error;
    EXPECT_NE(r.error.find("frame-000002.png"), std::string::npos) << r.error;
    EXPECT_EQ(r.error.find("frame-000003.png"), std::string::npos) << r.error;
    EXPECT_NE(r.error.find("and 3 more"), std::string::npos) << r.error;
    EXPECT_EQ(r.frame.metadata["file"], "frame-000006.png");
}

// Issue 20: a --loop replay whose files were removed (the folder kept) ended for good, "ready,
// no fault". A replay that yields nothing is a lost camera: an image gone says Lost at once
// (no corrupt frame counted), open() fails while the folder is empty, and works again with the
// files back.
TEST(ReplaySource, AFolderEmptiedWhileLoopingIsLostUntilItsFilesAreBack) {
    TempDir dir;
    writeFrames(dir, 3);
    ReplaySource replay({dir.folder(), false, 30, true});
    ASSERT_TRUE(replay.open().ok());
    for (int i = 0; i < 4; ++i)
        ASSERT_EQ(replay.grab(10ms).status, GrabStatus::Ok) << i; // into the second pass
    for (const auto& e : fs::directory_iterator(dir.folder()))
        fs::remove(e.path());
    const GrabResult gone = replay.grab(10ms);
    EXPECT_EQ(gone.status, GrabStatus::Lost);
    EXPECT_NE(gone.error.find("frame-000001.png is gone from"), std::string::npos) << gone.error;
    EXPECT_EQ(gone.skipped, 0U);
    EXPECT_EQ(replay.counters().skipped, 0U);
    replay.close();
    const auto empty = replay.open();
    ASSERT_FALSE(empty.ok());
    EXPECT_NE(empty.error().message.find("no images"), std::string::npos);
    writeFrames(dir, 2);
    ASSERT_TRUE(replay.open().ok());
    for (int i = 0; i < 3; ++i)
        EXPECT_EQ(replay.grab(10ms).status, GrabStatus::Ok) << i;
}

// cache_bytes: a loop's later passes give the frames decoded before, without reading their files,
// as far as the budget goes; the folder's removal is still a lost camera.
TEST(ReplaySource, ALoopKeepsItsDecodedFramesWithinItsBudget) {
    TempDir dir;
    writeFrames(dir, 3);
    ReplayOptions o{dir.folder(), false, 30, true};
    o.cache_bytes = std::uint64_t{2} * 24 * 32; // two of the three frames
    ReplaySource replay(o);
    ASSERT_TRUE(replay.open().ok());
    std::vector<cv::Mat> first;
    for (int i = 0; i < 3; ++i) {
        GrabResult r = replay.grab(10ms);
        ASSERT_EQ(r.status, GrabStatus::Ok) << i;
        first.push_back(r.frame.gray);
    }
    // The kept ones are given again, the same pixels (shared, never written), with their metadata.
    GrabResult again = replay.grab(10ms);
    ASSERT_EQ(again.status, GrabStatus::Ok);
    EXPECT_EQ(again.frame.gray.data, first[0].data);
    EXPECT_EQ(again.frame.metadata["file"], "frame-000000.png");
    fs::remove(dir.folder() / "frame-000001.png"); // kept: not noticed
    ASSERT_EQ(replay.grab(10ms).status, GrabStatus::Ok);
    fs::remove(dir.folder() / "frame-000002.png"); // beyond the budget: read again, and gone
    const GrabResult third = replay.grab(10ms);
    EXPECT_EQ(third.status, GrabStatus::Lost);
    EXPECT_NE(third.error.find("frame-000002.png is gone"), std::string::npos) << third.error;
    replay.close();
    // Without a budget every pass reads its files.
    TempDir plain;
    writeFrames(plain, 2);
    ReplaySource uncached({plain.folder(), false, 30, true});
    ASSERT_TRUE(uncached.open().ok());
    GrabResult a = uncached.grab(10ms);
    ASSERT_EQ(uncached.grab(10ms).status, GrabStatus::Ok);
    GrabResult b = uncached.grab(10ms);
    ASSERT_EQ(b.status, GrabStatus::Ok);
    EXPECT_NE(a.frame.gray.data, b.frame.gray.data);
    EXPECT_EQ(cv::norm(a.frame.gray, b.frame.gray, cv::NORM_INF), 0.0);
}

// Every file corrupt, from the start or from a later pass of a loop: no EndOfStream (which would
// end the replay for good), a lost camera naming what it skipped.
TEST(ReplaySource, APassWithoutASingleFrameIsLostNotTheEnd) {
    TempDir dir;
    dir.write("frame-000000.png", "not a PNG");
    dir.write("frame-000001.png", "nor this");
    ReplaySource bad({dir.folder(), false, 30, false});
    ASSERT_TRUE(bad.open().ok());
    const GrabResult r = bad.grab(10ms);
    EXPECT_EQ(r.status, GrabStatus::Lost);
    EXPECT_NE(r.error.find("no frame of"), std::string::npos) << r.error;
    EXPECT_NE(r.error.find("frame-000001.png"), std::string::npos) << r.error;
    EXPECT_EQ(r.skipped, 2U);

    writeFrames(dir, 2);
    ReplaySource looping({dir.folder(), false, 30, true});
    ASSERT_TRUE(looping.open().ok());
    ASSERT_EQ(looping.grab(10ms).status, GrabStatus::Ok);
    ASSERT_EQ(looping.grab(10ms).status, GrabStatus::Ok);
    dir.write("frame-000000.png", "broken since");
    dir.write("frame-000001.png", "broken since");
    const GrabResult l = looping.grab(10ms);
    EXPECT_EQ(l.status, GrabStatus::Lost);
    EXPECT_EQ(l.skipped, 2U);
    EXPECT_EQ(looping.counters().loops, 1U);

    // Without loop, a replay that delivered frames ends (EndOfStream) at its end.
    writeFrames(dir, 2);
    ReplaySource once({dir.folder(), false, 30, false});
    ASSERT_TRUE(once.open().ok());
    ASSERT_EQ(once.grab(10ms).status, GrabStatus::Ok);
    ASSERT_EQ(once.grab(10ms).status, GrabStatus::Ok);
    EXPECT_EQ(once.grab(10ms).status, GrabStatus::EndOfStream);
}

TEST(ReplaySource, AnImageDeclaringAHugeSizeIsSkippedBeforeDecoding) {
    TempDir dir;
    writeFrames(dir, 2);
    const auto huge = fima::testing::declaredJpeg(32000, 32000); // 1 GB to OpenCV, 236 bytes here
    dir.write("frame-000000.jpg", std::string(huge.begin(), huge.end()));
    ReplaySource replay({dir.folder(), false, 30, false});
    ASSERT_TRUE(replay.open().ok());
    std::string errors;
    int frames = 0;
    for (;;) {
        auto r = replay.grab(100ms);
        errors += r.error;
        if (r.status == GrabStatus::EndOfStream) break;
        ASSERT_EQ(r.status, GrabStatus::Ok);
        ++frames;
    }
    EXPECT_EQ(frames, 2);
    EXPECT_EQ(replay.counters().skipped, 1U);
    EXPECT_NE(errors.find("frame-000000.jpg"), std::string::npos) << errors;
    EXPECT_NE(errors.find("32000 x 32000"), std::string::npos) << errors;
}

TEST(ReplaySource, MetadataAndRealTimePacing) {
    TempDir dir;
    writeFrames(dir, 3);
    dir.write(kReplayMetadataFile, "{\"file\": \"frame-000000.png\", \"time_ms\": 1000, \"distance_mm\": 300}\n"
                                   "\n"
                                   "{\"file\": \"frame-000001.png\", \"time_ms\": 1050}\n");
    FakeClock clock;
    ReplaySource replay({dir.folder(), true, 10, false}, clock.pacing());
    ASSERT_TRUE(replay.open().ok());
    const auto t0 = clock.now;
    auto a = replay.grab(1s);
    ASSERT_EQ(a.status, GrabStatus::Ok);
    EXPECT_EQ(a.frame.metadata["distance_mm"], 300);
    EXPECT_EQ(a.frame.metadata["file"], "frame-000000.png");
    EXPECT_EQ(a.frame.capture_time, t0);
    // The second is due 50 ms on; with a 20 ms timeout it is not there yet.
    EXPECT_EQ(replay.grab(20ms).status, GrabStatus::Timeout);
    auto b = replay.grab(1s);
    ASSERT_EQ(b.status, GrabStatus::Ok);
    EXPECT_EQ(b.frame.capture_time, t0 + 50ms);
    EXPECT_EQ(b.frame.metadata["time_ms"], 1050);
    // The third has no time: one frame period (10 fps) after the one before.
    auto c = replay.grab(1s);
    ASSERT_EQ(c.status, GrabStatus::Ok);
    EXPECT_EQ(c.frame.capture_time, t0 + 150ms);
    EXPECT_EQ(clock.sleeps.back(), t0 + 150ms);
}

TEST(ReplaySource, BadMetadataIsRefusedWithItsLine) {
    TempDir dir;
    writeFrames(dir, 2);
    const std::vector<std::pair<std::string, std::string>> cases{
        {"{\"file\": \"frame-000000.png\"}\nnot json\n", "line 2: not JSON"},
        {"[1, 2]\n", "line 1: not a JSON object"},
        {"{\"time_ms\": 3}\n", "needs \"file\""},
        {"{\"file\": \"missing.png\"}\n", "no image 'missing.png'"},
        {"{\"file\": \"frame-000000.png\"}\n{\"file\": \"frame-000000.png\"}\n", "described twice"},
        {"{\"file\": \"frame-000000.png\", \"time_ms\": \"soon\"}\n", "time_ms must be a number"},
        {"{\"file\": \"frame-000000.png\", \"time_ms\": 50}\n{\"file\": \"frame-000001.png\", \"time_ms\": 10}\n",
         "before the frame it follows"},
    };
    for (const auto& [text, expected] : cases) {
        dir.write(kReplayMetadataFile, text);
        ReplaySource replay({dir.folder(), false, 30, false});
        auto s = replay.open();
        ASSERT_FALSE(s.ok()) << text;
        EXPECT_NE(s.error().message.find(expected), std::string::npos) << s.error().message;
    }
}

TEST(ReplaySource, MissingAndEmptyPaths) {
    TempDir dir;
    ReplaySource empty({dir.folder(), false, 30, false});
    auto s = empty.open();
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("no images"), std::string::npos);
    ReplaySource missing({dir.folder() / "nope", false, 30, false});
    EXPECT_FALSE(missing.open().ok());
    dir.write("clip.avi", "not a video at all");
    ReplaySource notvideo({dir.folder() / "clip.avi", false, 30, false});
    EXPECT_FALSE(notvideo.open().ok());
    EXPECT_FALSE(validate(ReplayOptions{dir.folder(), false, 0, false}).ok());
    EXPECT_EQ(notvideo.grab(1ms).status, GrabStatus::Lost);
}

TEST(ReplaySource, LoopsAndRefusesCameraControls) {
    TempDir dir;
    writeFrames(dir, 2);
    ReplaySource replay({dir.folder(), false, 30, true});
    ASSERT_TRUE(replay.open().ok());
    for (int i = 0; i < 5; ++i)
        ASSERT_EQ(replay.grab(10ms).status, GrabStatus::Ok);
    EXPECT_EQ(replay.counters().loops, 2U);
    CameraSettings s;
    s.exposure_us = 100;
    EXPECT_FALSE(replay.apply(s).ok());
    s = {};
    s.fps = 5;
    EXPECT_TRUE(replay.apply(s).ok());
    EXPECT_EQ(replay.current().fps, 5.0);
}

// The folder renamed away while serving (a disk unmounted, a folder moved): the source reports a
// lost camera, not the end of the replay, and opens again once the folder is back.
TEST(ReplaySource, AFolderThatGoesAwayIsLostAndOpensAgainWhenBack) {
    TempDir dir;
    writeFrames(dir, 3);
    const fs::path folder = dir.folder() / "replay";
    fs::create_directory(folder);
    for (const auto& e : fs::directory_iterator(dir.folder()))
        if (e.path().extension() == ".png") fs::rename(e.path(), folder / e.path().filename());
    ReplaySource replay({folder, false, 30, true});
    ASSERT_TRUE(replay.open().ok());
    ASSERT_EQ(replay.grab(10ms).status, GrabStatus::Ok);
    const fs::path aside = dir.folder() / "replay.moved";
    fs::rename(folder, aside);
    const GrabResult gone = replay.grab(10ms);
    EXPECT_EQ(gone.status, GrabStatus::Lost);
    EXPECT_NE(gone.error.find("is gone"), std::string::npos) << gone.error;
    replay.close();
    EXPECT_FALSE(replay.open().ok());
    fs::rename(aside, folder);
    ASSERT_TRUE(replay.open().ok());
    for (int i = 0; i < 4; ++i)
        EXPECT_EQ(replay.grab(10ms).status, GrabStatus::Ok) << i;
}

TEST(ReplaySource, VideoFileAtItsOwnRate) {
    TempDir dir;
    const fs::path file = dir.folder() / "clip.avi";
    {
        cv::VideoWriter w(file.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 25, {64, 48}, true);
        ASSERT_TRUE(w.isOpened());
        for (int i = 0; i < 6; ++i)
            w.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar(40 * i, 40 * i, 40 * i)));
    }
    FakeClock clock;
    ReplaySource replay({file, true, 10, false}, clock.pacing());
    ASSERT_TRUE(replay.open().ok());
    EXPECT_EQ(replay.current().fps, 25.0);
    const auto t0 = clock.now;
    int n = 0;
    for (;;) {
        auto r = replay.grab(1s);
        if (r.status == GrabStatus::EndOfStream) break;
        ASSERT_EQ(r.status, GrabStatus::Ok) << r.error;
        EXPECT_EQ(r.frame.gray.type(), CV_8UC1);
        EXPECT_NEAR(r.frame.gray.at<std::uint8_t>(20, 20), 40 * n, 6);
        EXPECT_EQ(r.frame.capture_time, t0 + n * 40ms);
        ++n;
    }
    EXPECT_EQ(n, 6);
}
