// The recorder: a ring of the last frames, saved as a replay folder on demand or on a no-read.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <fstream>
#include <functional>
#include <iterator>

#include <opencv2/imgcodecs.hpp>

#include "core/calib/calibration.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "server/camera/replay_source.hpp"
#include "server/pipeline/frame_pipeline.hpp"
#include "server/pipeline/frame_recorder.hpp"
#include "server/pipeline/frame_result_json.hpp"
#include "tests/support/temp_dir.hpp"

using namespace fima;
using namespace fima::server;
namespace fs = std::filesystem;

namespace {

using fima::testing::TempDir;

ResultPtr result(std::uint64_t seq, FrameState state, std::uint8_t level = 0) {
    auto r = std::make_shared<FrameResult>();
    r->stream = "cam0";
    r->sequence = seq;
    r->state = state;
    r->frame.source_id = "test";
    r->frame.source_sequence = seq;
    r->frame.capture_time = SteadyClock::time_point(std::chrono::milliseconds(1000 + 16 * seq));
    r->frame.gray = cv::Mat(12, 16, CV_8UC1, cv::Scalar(level == 0 ? static_cast<int>(seq) : level));
    r->emitted = r->frame.capture_time + std::chrono::milliseconds(5);
    return r;
}

std::vector<nlohmann::json> readLines(const fs::path& file) {
    std::vector<nlohmann::json> out;
    std::ifstream in(file);
    for (std::string line; std::getline(in, line);)
        out.push_back(nlohmann::json::parse(line));
    return out;
}

} // namespace

TEST(FrameRecorder, SavesTheLastFramesAsAReplayFolder) {
    TempDir dir;
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.folder();
    o.capacity = 5;
    auto rec = FrameRecorder::create(o, bus);
    ASSERT_TRUE(rec.ok()) << rec.error().message;
    EXPECT_FALSE((*rec)->save("empty").ok()); // nothing yet
    for (std::uint64_t i = 0; i < 12; ++i)
        bus.onResult(result(i, FrameState::Read));
    (*rec)->sync();
    const auto saved = (*rec)->save("by hand!");
    ASSERT_TRUE(saved.ok()) << saved.error().message;
    EXPECT_NE(saved->filename().string().find("byhand"), std::string::npos);
    const auto lines = readLines(*saved / "frames.jsonl");
    ASSERT_EQ(lines.size(), 5U);
    for (std::size_t i = 0; i < lines.size(); ++i) {
        const auto& l = lines[i];
        EXPECT_EQ(l.at("result").at("sequence"), 7 + i); // the last five
        EXPECT_DOUBLE_EQ(l.at("time_ms").get<double>(), 16.0 * static_cast<double>(i));
        const cv::Mat img = cv::imread((*saved / l.at("file").get<std::string>()).string(), cv::IMREAD_UNCHANGED);
        ASSERT_FALSE(img.empty());
        EXPECT_EQ(img.at<uchar>(0, 0), 7 + i); // lossless
    }
    const auto info = nlohmann::json::parse(std::ifstream(*saved / "recording.json"));
    EXPECT_EQ(info.at("format"), "fima-recording/1");
    EXPECT_EQ(info.at("frames"), 5);
    EXPECT_EQ((*rec)->stats().recordings, 1U);
}

// A live change of the camera's resolution: the frames of the old size leave the ring (a
// recording, and so its replay, holds one size), and the calibration set since is the one written.
TEST(FrameRecorder, ANewFrameSizeStartsTheRingAfreshWithTheNewCalibration) {
    TempDir dir;
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.folder();
    o.capacity = 10;
    o.calibration = nlohmann::json{{"image_size", {16, 12}}};
    auto rec = FrameRecorder::create(o, bus);
    ASSERT_TRUE(rec.ok()) << rec.error().message;
    for (std::uint64_t i = 0; i < 4; ++i)
        bus.onResult(result(i, FrameState::Read));
    (*rec)->sync();
    (*rec)->setCalibration(nlohmann::json{{"image_size", {32, 24}}});
    for (std::uint64_t i = 4; i < 6; ++i) {
        auto r = std::make_shared<FrameResult>(*result(i, FrameState::Read));
        r->frame.gray = cv::Mat(24, 32, CV_8UC1, cv::Scalar(1));
        bus.onResult(r);
    }
    (*rec)->sync();
    const auto saved = (*rec)->save("resized");
    ASSERT_TRUE(saved.ok()) << saved.error().message;
    const auto lines = readLines(*saved / "frames.jsonl");
    ASSERT_EQ(lines.size(), 2U);
    EXPECT_EQ(lines[0].at("result").at("sequence"), 4);
    const auto cal = nlohmann::json::parse(std::ifstream(*saved / "calibration.json"));
    EXPECT_EQ(cal.at("image_size"), nlohmann::json({32, 24}));
}

TEST(FrameRecorder, SavesWhenReadingStopsAtMostOncePerInterval) {
    TempDir dir;
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.folder();
    o.capacity = 10;
    o.save_on_no_read = true;
    o.min_auto_interval = std::chrono::seconds(3600);
    auto rec = FrameRecorder::create(o, bus);
    ASSERT_TRUE(rec.ok());
    std::uint64_t seq = 0;
    for (int i = 0; i < 3; ++i)
        bus.onResult(result(seq++, FrameState::NoRead)); // never read yet: no recording
    (*rec)->sync();
    EXPECT_EQ((*rec)->stats().recordings, 0U);
    for (int i = 0; i < 4; ++i)
        bus.onResult(result(seq++, FrameState::ValidPose));
    bus.onResult(result(seq++, FrameState::NoRead)); // reading stopped: saved
    for (int i = 0; i < 2; ++i)
        bus.onResult(result(seq++, FrameState::ValidPose));
    bus.onResult(result(seq++, FrameState::NoRead)); // again, but within the interval: not saved
    (*rec)->sync();
    const auto st = (*rec)->stats();
    EXPECT_EQ(st.recordings, 1U) << st.last_error;
    const auto lines = readLines(fs::path(st.last_path) / "frames.jsonl");
    ASSERT_EQ(lines.size(), 8U); // everything up to the no-read
    EXPECT_EQ(lines.back().at("result").at("state"), "no_read");
}

TEST(FrameRecorder, KeepsAtMostMaxRecordings) {
    TempDir dir;
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.folder();
    o.max_recordings = 2;
    auto rec = FrameRecorder::create(o, bus);
    ASSERT_TRUE(rec.ok());
    bus.onResult(result(0, FrameState::Read));
    (*rec)->sync();
    for (int i = 0; i < 4; ++i)
        ASSERT_TRUE((*rec)->save("n" + std::to_string(i)).ok());
    int folders = 0;
    for (const auto& e : fs::directory_iterator(dir.folder()))
        folders += e.is_directory() ? 1 : 0;
    EXPECT_EQ(folders, 2);
}

namespace {

std::vector<std::string> folderNames(const fs::path& dir) {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(dir))
        if (e.is_directory()) out.push_back(e.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
}

std::uint64_t bytesUnder(const fs::path& dir) {
    std::uint64_t total = 0;
    for (const auto& e : fs::recursive_directory_iterator(dir))
        if (e.is_regular_file()) total += e.file_size();
    return total;
}

// A frame of noise: its PNG is about as big as its pixels (40 KB).
ResultPtr noisy(std::uint64_t seq) {
    auto r = std::make_shared<FrameResult>(*result(seq, FrameState::Read));
    r->frame.gray = cv::Mat(200, 200, CV_8UC1);
    cv::randu(r->frame.gray, 0, 256);
    return r;
}

} // namespace

// Recordings are ordered by the sequence in their names, never by the clock: a folder from before
// sequences (its UTC stamp in the future, as after an NTP step back) counts as the oldest, and a
// numbered one with a stamp in 1970 is still newer. A half save a kill left goes at start.
TEST(FrameRecorder, OrdersAndPrunesBySequenceNotByTheClockAndRemovesHalfSavesAtStart) {
    TempDir dir;
    for (const char* name : {"rec-20991231T235959.000Z-no-read", "rec-00000007-19700101T000000Z-manual",
                             ".rec-00000009-20240101T000000Z-no-read.partial", "other"})
        fs::create_directories(dir.folder() / name);
    std::ofstream(dir.folder() / ".rec-00000009-20240101T000000Z-no-read.partial" / "frame-000000.png") << "half";
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.folder();
    o.max_recordings = 3;
    auto rec = FrameRecorder::create(o, bus);
    ASSERT_TRUE(rec.ok()) << rec.error().message;
    EXPECT_EQ((*rec)->stats().partials_removed, 1U);
    EXPECT_EQ(folderNames(dir.folder()), (std::vector<std::string>{"other", "rec-00000007-19700101T000000Z-manual",
                                                                   "rec-20991231T235959.000Z-no-read"}));
    bus.onResult(result(0, FrameState::Read));
    (*rec)->sync();
    auto first = (*rec)->save("a");
    ASSERT_TRUE(first.ok()) << first.error().message;
    EXPECT_EQ(first->filename().string().rfind("rec-00000008-", 0), 0U) << first->filename();
    EXPECT_EQ(first->filename().string().substr(first->filename().string().size() - 2), "-a");
    ASSERT_TRUE((*rec)->save("b").ok()); // four: the one from before sequences goes
    auto names = folderNames(dir.folder());
    ASSERT_EQ(names.size(), 4U); // "other" is not a recording
    EXPECT_EQ(names[1], "rec-00000007-19700101T000000Z-manual");
    EXPECT_EQ(names[3].rfind("rec-00000009-", 0), 0U);
    ASSERT_TRUE((*rec)->save("c").ok()); // then the oldest numbered one, whatever its time stamp
    names = folderNames(dir.folder());
    ASSERT_EQ(names.size(), 4U);
    EXPECT_EQ(names[1].rfind("rec-00000008-", 0), 0U);
    EXPECT_EQ(names[3].rfind("rec-00000010-", 0), 0U);
    EXPECT_EQ((*rec)->stats().pruned, 2U);
    // A new recorder numbers on from the highest.
    rec->reset();
    auto again = FrameRecorder::create(o, bus);
    ASSERT_TRUE(again.ok());
    bus.onResult(result(1, FrameState::Read));
    (*again)->sync();
    auto next = (*again)->save("d");
    ASSERT_TRUE(next.ok());
    EXPECT_EQ(next->filename().string().rfind("rec-00000011-", 0), 0U) << next->filename();
}

// The space budget: the recordings take at most max_bytes together, and a save leaves
// keep_free_bytes free on their file system (here a fake 1.5 MB disk): the oldest go first, a
// recording that cannot fit is not saved, and one that the disk filling up meanwhile would push
// below the room kept stops and leaves nothing behind.
TEST(FrameRecorder, KeepsWithinItsByteBudgetAndTheFreeSpaceKeptOldestFirst) {
    TempDir dir;
    ResultBus bus;
    std::atomic<std::uint64_t> other{0}; // what else takes the fake disk
    std::atomic<bool> fill_while_writing{false};
    constexpr std::uint64_t kDisk = 1'500'000;
    RecorderOptions o;
    o.directory = dir.folder();
    o.capacity = 5; // 5 x 40 KB: ~270 KB estimated, ~200 KB written
    o.max_recordings = 100;
    o.max_bytes = 700'000;
    o.keep_free_bytes = 500'000;
    o.free_bytes = [&](const fs::path& folder) -> std::optional<std::uint64_t> {
        std::uint64_t used = bytesUnder(folder) + other.load();
        if (fill_while_writing) {
            for (const auto& e : fs::directory_iterator(folder))
                if (e.path().filename().string().find(".partial") != std::string::npos && bytesUnder(e.path()) > 80'000)
                    used = kDisk;
        }
        return used >= kDisk ? 0 : kDisk - used;
    };
    auto rec = FrameRecorder::create(o, bus);
    ASSERT_TRUE(rec.ok());
    for (std::uint64_t i = 0; i < 5; ++i)
        bus.onResult(noisy(i));
    (*rec)->sync();
    std::vector<fs::path> saved;
    for (int i = 0; i < 6; ++i) {
        auto p = (*rec)->save("n" + std::to_string(i));
        ASSERT_TRUE(p.ok()) << p.error().message;
        saved.push_back(*p);
        const auto used = bytesUnder(dir.folder());
        EXPECT_LE(used, o.max_bytes) << i;
        EXPECT_EQ((*rec)->stats().bytes, used) << i;
        EXPECT_GE(kDisk - used, o.keep_free_bytes) << i;
    }
    EXPECT_EQ(folderNames(dir.folder()).size(), 3U); // 3 x ~200 KB within 700 KB
    EXPECT_FALSE(fs::exists(saved[0]));
    EXPECT_FALSE(fs::exists(saved[2]));
    EXPECT_TRUE(fs::exists(saved[3]));
    // Other files take the disk: the oldest recordings go to keep the room for the store.
    other = 500'000;
    ASSERT_TRUE((*rec)->save("tight").ok());
    EXPECT_LE(folderNames(dir.folder()).size(), 2U);
    EXPECT_GE(kDisk - bytesUnder(dir.folder()) - other, o.keep_free_bytes);
    // No room even without a recording: none is saved, and why is said.
    other = 800'000;
    auto refused = (*rec)->save("none");
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.error().message.find("kept free for the store"), std::string::npos) << refused.error().message;
    EXPECT_TRUE(folderNames(dir.folder()).empty());
    // The disk filling while a recording is written: it stops, nothing half-written stays.
    other = 0;
    fill_while_writing = true;
    auto stopped = (*rec)->save("stopped");
    ASSERT_FALSE(stopped.ok());
    EXPECT_NE(stopped.error().message.find("while it was written"), std::string::npos) << stopped.error().message;
    EXPECT_TRUE(folderNames(dir.folder()).empty());
    EXPECT_EQ((*rec)->stats().failures, 2U);
    // A recording bigger than the whole budget is refused before anything is written.
    fill_while_writing = false;
    RecorderOptions small = o;
    small.directory = dir.folder() / "small";
    small.max_bytes = 100'000;
    auto tiny = FrameRecorder::create(small, bus);
    ASSERT_TRUE(tiny.ok());
    for (std::uint64_t i = 0; i < 5; ++i)
        bus.onResult(noisy(10 + i));
    (*tiny)->sync();
    auto too_big = (*tiny)->save("big");
    ASSERT_FALSE(too_big.ok());
    EXPECT_NE(too_big.error().message.find("more than the"), std::string::npos) << too_big.error().message;
}

TEST(FrameRecorder, ABadDirectoryIsAClearError) {
    TempDir dir;
    std::ofstream(dir.folder() / "file") << "x";
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.folder() / "file" / "sub";
    const auto rec = FrameRecorder::create(o, bus);
    ASSERT_FALSE(rec.ok());
    EXPECT_NE(rec.error().message.find("cannot create"), std::string::npos);
    o.directory.clear();
    EXPECT_FALSE(FrameRecorder::create(o, bus).ok());
}

TEST(FrameResultJson, DeterministicPartLeavesTimesOut) {
    const auto r = result(3, FrameState::NoRead);
    const auto j = frameResultJson(*r);
    EXPECT_EQ(j.at("sequence"), 3);
    EXPECT_EQ(j.at("state"), "no_read");
    EXPECT_TRUE(j.contains("latency_ms"));
    const auto d = deterministicPart(j);
    EXPECT_FALSE(d.contains("latency_ms"));
    EXPECT_FALSE(d.contains("stage_ms"));
    EXPECT_TRUE(d.contains("detections"));
}

// A recording replays through the same pipeline and gives the same detections and poses, with the
// intrinsics it carries in its calibration.json.
TEST(FrameRecorder, RecordThenReplayGivesIdenticalResults) {
    marker::MarkerRequest req;
    req.payload = "DAH-pattern";
    const auto m = marker::buildMarker(req).value();
    sim::CameraModel cam;
    cam.fx = cam.fy = 900;
    auto runPipeline = [&](const std::function<bool(Frame&)>& next, ResultBus& bus,
                           const pose::CameraIntrinsics& intr) {
        PipelineOptions po;
        po.workers = 2;
        FramePipeline pipeline(po, bus);
        StreamConfig sc;
        sc.name = "cam0";
        sc.queue_capacity = 64;
        sc.pose.camera = intr;
        const auto id = pipeline.addStream(sc);
        Frame f;
        while (next(f))
            pipeline.submit(id, f);
        pipeline.drain();
    };

    TempDir dir;
    ResultBus bus;
    RecorderOptions ro;
    ro.directory = dir.folder();
    ro.capacity = 16;
    ro.calibration = calib::calibrationJson(calib::calibrationOfModel(cam));
    auto rec = FrameRecorder::create(ro, bus);
    ASSERT_TRUE(rec.ok());
    auto first = bus.subscribe(64);
    int k = 0;
    runPipeline(
        [&](Frame& f) {
            if (k == 8) return false;
            sim::SceneOptions so;
            so.seed = static_cast<std::uint32_t>(k + 1);
            so.noise_sigma = 2;
            so.blur_sigma_px = 0.7;
            so.occluding_circles = k % 3 == 2 ? 10 : 0; // some frames hard, some unreadable
            f = Frame{};
            f.source_id = "sim";
            f.source_sequence = static_cast<std::uint64_t>(k);
            f.capture_time = SteadyClock::now();
            f.gray =
                sim::renderScene(m, cam, sim::facingPose(220 - 12.0 * k, 15 - 2.0 * k, 4, 3.0 * k), so).value().image;
            ++k;
            return true;
        },
        bus, pose::CameraIntrinsics{cam.matrix(), {}});
    (*rec)->sync();
    const auto saved = (*rec)->save("replay-test");
    ASSERT_TRUE(saved.ok()) << saved.error().message;
    std::vector<nlohmann::json> original;
    while (auto r = first->tryPop())
        original.push_back(deterministicPart(frameResultJson(*r)));
    ASSERT_EQ(original.size(), 8U);

    std::ifstream cal_file(std::filesystem::path(*saved) / "calibration.json");
    ASSERT_TRUE(cal_file.good()) << "the recording carries its calibration";
    const std::string cal_text((std::istreambuf_iterator<char>(cal_file)), std::istreambuf_iterator<char>());
    const auto cal = calib::parseCalibration(cal_text);
    ASSERT_TRUE(cal.ok()) << cal.error().message;
    const pose::CameraIntrinsics recorded_intr{cal->camera_matrix, cal->distortion};

    ReplayOptions rp;
    rp.path = *saved;
    rp.real_time = false;
    ReplaySource replay(rp);
    ASSERT_TRUE(replay.open().ok());
    ResultBus bus2;
    auto second = bus2.subscribe(64);
    std::vector<nlohmann::json> recorded;
    runPipeline(
        [&](Frame& f) {
            auto g = replay.grab(std::chrono::milliseconds(1000));
            if (g.status != GrabStatus::Ok) return false;
            recorded.push_back(deterministicPart(g.frame.metadata.at("result")));
            f = std::move(g.frame);
            return true;
        },
        bus2, recorded_intr);
    std::vector<nlohmann::json> replayed;
    while (auto r = second->tryPop())
        replayed.push_back(deterministicPart(frameResultJson(*r)));
    ASSERT_EQ(replayed.size(), original.size());
    int read = 0;
    for (std::size_t i = 0; i < original.size(); ++i) {
        EXPECT_EQ(replayed[i], original[i]) << "frame " << i;
        EXPECT_EQ(recorded[i], original[i]) << "frame " << i; // what the recording says it saw
        read += original[i].at("state") != "no_read" ? 1 : 0;
    }
    EXPECT_GE(read, 5); // the comparison covers frames with poses, not only empty ones
}
