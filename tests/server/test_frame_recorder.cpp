// The recorder: a ring of the last frames, saved as a replay folder on demand or on a no-read.
#include <gtest/gtest.h>

#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "server/pipeline/frame_recorder.hpp"
#include "server/pipeline/frame_result_json.hpp"

using namespace fima;
using namespace fima::server;
namespace fs = std::filesystem;

namespace {

struct TempDir {
    fs::path path;
    TempDir() {
        path = fs::temp_directory_path() / ("fima-rec-" + std::to_string(::getpid()) + "-" +
                                            std::to_string(SteadyClock::now().time_since_epoch().count()));
        fs::create_directories(path);
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path, ec);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    TempDir(TempDir&&) = delete;
    TempDir& operator=(TempDir&&) = delete;
};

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
    o.directory = dir.path;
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

TEST(FrameRecorder, SavesWhenReadingStopsAtMostOncePerInterval) {
    TempDir dir;
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.path;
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
    o.directory = dir.path;
    o.max_recordings = 2;
    auto rec = FrameRecorder::create(o, bus);
    ASSERT_TRUE(rec.ok());
    bus.onResult(result(0, FrameState::Read));
    (*rec)->sync();
    for (int i = 0; i < 4; ++i)
        ASSERT_TRUE((*rec)->save("n" + std::to_string(i)).ok());
    int folders = 0;
    for (const auto& e : fs::directory_iterator(dir.path))
        folders += e.is_directory() ? 1 : 0;
    EXPECT_EQ(folders, 2);
}

TEST(FrameRecorder, ABadDirectoryIsAClearError) {
    TempDir dir;
    std::ofstream(dir.path / "file") << "x";
    ResultBus bus;
    RecorderOptions o;
    o.directory = dir.path / "file" / "sub";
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
