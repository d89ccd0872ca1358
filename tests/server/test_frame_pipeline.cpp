// The frame pipeline: parallel detection, ordered emission, bounded queues, pose in order.
#include <gtest/gtest.h>

#include <atomic>
#include <condition_variable>
#include <mutex>
#include <random>
#include <thread>

#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "server/pipeline/frame_pipeline.hpp"

using namespace fima;
using namespace fima::server;
using namespace std::chrono_literals;

namespace {

// Records what reaches it, checking the per-stream order as it goes.
class RecordingSink : public ResultSink {
  public:
    void onResult(const std::shared_ptr<const FrameResult>& r) override {
        const std::lock_guard lock(mutex_);
        auto& seqs = sequences_[r->stream];
        if (!seqs.empty() && r->sequence <= seqs.back()) ++out_of_order_;
        seqs.push_back(r->sequence);
        // The detection must be the one of this frame: the fake detector echoes the frame's id.
        if (r->detection.candidates_aruco != static_cast<int>(r->frame.source_sequence)) ++mismatched_;
        results_.push_back(r);
    }
    std::vector<std::uint64_t> sequences(const std::string& stream) {
        const std::lock_guard lock(mutex_);
        return sequences_[stream];
    }
    int outOfOrder() {
        const std::lock_guard lock(mutex_);
        return out_of_order_;
    }
    int mismatched() {
        const std::lock_guard lock(mutex_);
        return mismatched_;
    }
    std::vector<std::shared_ptr<const FrameResult>> results() {
        const std::lock_guard lock(mutex_);
        return results_;
    }

  private:
    std::mutex mutex_;
    std::map<std::string, std::vector<std::uint64_t>> sequences_;
    std::vector<std::shared_ptr<const FrameResult>> results_;
    int out_of_order_ = 0;
    int mismatched_ = 0;
};

Frame makeFrame(std::uint64_t id) {
    Frame f;
    f.source_id = "test";
    f.source_sequence = id;
    f.capture_time = SteadyClock::now();
    f.gray = cv::Mat(8, 8, CV_8UC1, cv::Scalar(id % 256));
    return f;
}

// A camera frame holding `gray`, numbered `k`.
Frame simFrame(const cv::Mat& gray, std::uint64_t k) {
    Frame f;
    f.source_id = "sim";
    f.source_sequence = k;
    f.capture_time = SteadyClock::now();
    f.gray = gray;
    return f;
}

// A stream with the simulated camera's intrinsics and room for `capacity` waiting frames.
StreamConfig simStream(std::size_t capacity) {
    StreamConfig sc;
    sc.name = "cam0";
    sc.queue_capacity = capacity;
    pose::CameraIntrinsics intr;
    intr.matrix = sim::CameraModel{}.matrix();
    sc.pose.camera = intr;
    return sc;
}

// Every frame through a pipeline of two real detectors, in order: the results.
std::vector<std::shared_ptr<const FrameResult>> runThrough(const StreamConfig& sc, const std::vector<cv::Mat>& frames);

// A detector that takes a random time (0-4 ms) and tags its result with the frame's id.
struct RandomDelayDetector {
    std::shared_ptr<std::atomic<int>> active = std::make_shared<std::atomic<int>>(0);
    std::shared_ptr<std::atomic<int>> max_active = std::make_shared<std::atomic<int>>(0);
    std::chrono::microseconds max_delay{4000};
    detect::DetectionResult operator()(const cv::Mat& gray, const detect::DetectorOptions&) const {
        const int now = ++*active;
        int prev = max_active->load();
        while (now > prev && !max_active->compare_exchange_weak(prev, now)) {}
        thread_local std::mt19937 rng(std::hash<std::thread::id>{}(std::this_thread::get_id()));
        std::this_thread::sleep_for(std::chrono::microseconds(
            std::uniform_int_distribution<long>(0, static_cast<long>(max_delay.count()))(rng)));
        detect::DetectionResult r;
        r.candidates_aruco = gray.at<uchar>(0, 0); // the frame's id (mod 256), see makeFrame
        --*active;
        return r;
    }
};

std::vector<std::shared_ptr<const FrameResult>> runThrough(const StreamConfig& sc, const std::vector<cv::Mat>& frames) {
    RecordingSink sink;
    PipelineOptions o;
    o.workers = 2;
    FramePipeline pipeline(o, sink);
    const auto id = pipeline.addStream(sc);
    for (std::size_t k = 0; k < frames.size(); ++k)
        pipeline.submit(id, simFrame(frames[k], k));
    pipeline.drain();
    return sink.results();
}

} // namespace

TEST(FramePipeline, OrderedUnderRandomDelaysNothingLostWhenTheQueueHasRoom) {
    RecordingSink sink;
    RandomDelayDetector det;
    PipelineOptions o;
    o.workers = 4;
    FramePipeline pipeline(o, sink, det);
    StreamConfig sc;
    sc.name = "cam0";
    sc.queue_capacity = 1000;
    const auto id = pipeline.addStream(sc);
    for (std::uint64_t i = 0; i < 400; ++i) {
        ASSERT_EQ(pipeline.submit(id, makeFrame(i % 256)), i);
    }
    pipeline.drain();
    const auto seqs = sink.sequences("cam0");
    ASSERT_EQ(seqs.size(), 400U);
    for (std::uint64_t i = 0; i < 400; ++i)
        EXPECT_EQ(seqs[i], i);
    EXPECT_EQ(sink.outOfOrder(), 0);
    EXPECT_EQ(sink.mismatched(), 0);
    const auto st = pipeline.stats(id);
    EXPECT_EQ(st.submitted, 400U);
    EXPECT_EQ(st.emitted, 400U);
    EXPECT_EQ(st.dropped, 0U);
    EXPECT_GT(*det.max_active, 1); // frames were detected in parallel
    // Each result's times are in the order of its steps, and a frame emitted later did not leave
    // the ordered stage before the one before it.
    SteadyClock::time_point last_emitted{};
    for (const auto& r : sink.results()) {
        EXPECT_LE(r->frame.capture_time, r->submitted);
        EXPECT_LE(r->submitted, r->detect_start);
        EXPECT_LE(r->detect_start, r->detect_end);
        EXPECT_LE(r->detect_end, r->ordered);
        EXPECT_LE(r->ordered, r->emitted);
        EXPECT_LE(last_emitted, r->ordered);
        last_emitted = r->emitted;
    }
}

TEST(FramePipeline, AFullQueueDropsTheOldestWaitingFrameAndCountsIt) {
    RecordingSink sink;
    RandomDelayDetector det;
    det.max_delay = std::chrono::microseconds(3000);
    PipelineOptions o;
    o.workers = 2;
    FramePipeline pipeline(o, sink, det);
    StreamConfig sc;
    sc.name = "cam0";
    sc.queue_capacity = 2;
    const auto id = pipeline.addStream(sc);
    for (std::uint64_t i = 0; i < 300; ++i) // far faster than 2 workers at ~1.5 ms a frame
        pipeline.submit(id, makeFrame(i % 256));
    pipeline.drain();
    const auto st = pipeline.stats(id);
    const auto seqs = sink.sequences("cam0");
    EXPECT_GT(st.dropped, 0U);
    EXPECT_EQ(st.emitted + st.dropped, 300U);
    EXPECT_EQ(seqs.size(), st.emitted);
    EXPECT_EQ(sink.outOfOrder(), 0);
    EXPECT_EQ(sink.mismatched(), 0);
    // The newest frame always survives: only older waiting frames are dropped.
    EXPECT_EQ(seqs.back(), 299U);
    EXPECT_EQ(st.waiting, 0U);
    EXPECT_EQ(st.in_flight, 0U);
}

TEST(FramePipeline, StreamsAreOrderedEachOnTheirOwn) {
    RecordingSink sink;
    RandomDelayDetector det;
    PipelineOptions o;
    o.workers = 3;
    FramePipeline pipeline(o, sink, det);
    StreamConfig a, b;
    a.name = "left";
    b.name = "right";
    a.queue_capacity = b.queue_capacity = 500;
    const auto ia = pipeline.addStream(a), ib = pipeline.addStream(b);
    std::thread ta([&] {
        for (std::uint64_t i = 0; i < 150; ++i)
            pipeline.submit(ia, makeFrame(i));
    });
    std::thread tb([&] {
        for (std::uint64_t i = 0; i < 150; ++i)
            pipeline.submit(ib, makeFrame(i));
    });
    ta.join();
    tb.join();
    pipeline.drain();
    EXPECT_EQ(sink.sequences("left").size(), 150U);
    EXPECT_EQ(sink.sequences("right").size(), 150U);
    EXPECT_EQ(sink.outOfOrder(), 0);
    EXPECT_EQ(sink.mismatched(), 0);
}

// Two cameras under overload, one worker: each tick brings a frame of each and the worker detects
// one. Camera "late"'s frames reach the reader 50 ms after their exposure, camera "prompt"'s at
// once, so late's always look older: picking the oldest frame gave late every detection and prompt
// none. Round robin gives each half. The detector is gated so that every tick is the same.
TEST(FramePipeline, AnOverloadedWorkerServesEveryCameraInTurn) {
    struct Gate {
        std::mutex m;
        std::condition_variable cv;
        int started = 0, permits = 0;
        bool open = false;
    };
    auto gate = std::make_shared<Gate>();
    auto detect = [gate](const cv::Mat& gray, const detect::DetectorOptions&) {
        std::unique_lock lock(gate->m);
        ++gate->started;
        gate->cv.notify_all();
        gate->cv.wait(lock, [&] { return gate->open || gate->permits > 0; });
        if (!gate->open) --gate->permits;
        detect::DetectionResult r;
        r.candidates_aruco = gray.at<uchar>(0, 0);
        return r;
    };
    RecordingSink sink;
    PipelineOptions o;
    o.workers = 1;
    FramePipeline pipeline(o, sink, detect);
    StreamConfig late, prompt;
    late.name = "late";
    prompt.name = "prompt";
    late.queue_capacity = prompt.queue_capacity = 2;
    const auto il = pipeline.addStream(late), ip = pipeline.addStream(prompt);
    auto frameOf = [](std::uint64_t k, std::chrono::milliseconds delay) {
        Frame f = makeFrame(k % 256);
        f.capture_time = SteadyClock::now() - delay;
        return f;
    };
    constexpr int kTicks = 100;
    for (int k = 0; k < kTicks; ++k) {
        pipeline.submit(il, frameOf(k, 50ms));
        pipeline.submit(ip, frameOf(k, 0ms));
        std::unique_lock lock(gate->m);
        if (k > 0) ++gate->permits; // the frame being detected finishes; the worker takes the next
        gate->cv.notify_all();
        ASSERT_TRUE(gate->cv.wait_for(lock, 10s, [&] { return gate->started == k + 1; })) << "tick " << k;
    }
    {
        const std::lock_guard lock(gate->m);
        gate->open = true;
    }
    gate->cv.notify_all();
    pipeline.drain();
    const auto sl = pipeline.stats(il), sp = pipeline.stats(ip);
    EXPECT_EQ(sl.emitted + sl.dropped, static_cast<std::uint64_t>(kTicks));
    EXPECT_EQ(sp.emitted + sp.dropped, static_cast<std::uint64_t>(kTicks));
    // kTicks detections and the last frames waiting, shared: each camera about half.
    EXPECT_GE(sl.emitted, 45U);
    EXPECT_GE(sp.emitted, 45U);
    EXPECT_EQ(sink.outOfOrder(), 0);
    EXPECT_EQ(sink.mismatched(), 0);
}

TEST(FramePipeline, StopFinishesWhatIsBeingDetectedAndDropsWhatWaits) {
    RecordingSink sink;
    RandomDelayDetector det;
    det.max_delay = std::chrono::microseconds(20000);
    PipelineOptions o;
    o.workers = 1;
    FramePipeline pipeline(o, sink, det);
    StreamConfig sc;
    sc.name = "cam0";
    sc.queue_capacity = 50;
    const auto id = pipeline.addStream(sc);
    for (std::uint64_t i = 0; i < 20; ++i)
        pipeline.submit(id, makeFrame(i));
    pipeline.stop();
    EXPECT_FALSE(pipeline.submit(id, makeFrame(99)).has_value());
    const auto st = pipeline.stats(id);
    EXPECT_EQ(st.emitted + st.dropped, 20U);
    EXPECT_EQ(sink.outOfOrder(), 0);
    pipeline.stop(); // idempotent
}

TEST(FramePipeline, ADetectorFailureIsANoReadAndTheWorkerLivesOn) {
    RecordingSink sink;
    std::atomic<int> calls{0};
    PipelineOptions o;
    o.workers = 2;
    FramePipeline pipeline(o, sink, [&](const cv::Mat&, const detect::DetectorOptions&) -> detect::DetectionResult {
        if (++calls % 2 == 0) throw std::runtime_error("boom");
        return {};
    });
    StreamConfig sc;
    sc.name = "cam0";
    sc.queue_capacity = 100;
    const auto id = pipeline.addStream(sc);
    for (std::uint64_t i = 0; i < 10; ++i)
        pipeline.submit(id, makeFrame(0));
    pipeline.drain();
    EXPECT_EQ(pipeline.stats(id).emitted, 10U);
    EXPECT_EQ(pipeline.stats(id).no_reads, 10U);
}

TEST(FramePipeline, PosesRunInOrderWithTheRealDetector) {
    marker::MarkerRequest r;
    r.payload = "DAH-pattern";
    const auto m = marker::buildMarker(r).value();
    sim::CameraModel cam;
    cam.fx = cam.fy = 900;
    std::vector<cv::Mat> frames;
    for (int k = 0; k < 6; ++k) {
        sim::SceneOptions so;
        so.seed = static_cast<std::uint32_t>(k + 1);
        so.noise_sigma = 2;
        so.blur_sigma_px = 0.6;
        frames.push_back(sim::renderScene(m, cam, sim::facingPose(200 - 10.0 * k, 10, 5, 0), so).value().image);
    }
    StreamConfig sc = simStream(10);
    sc.pose.camera->matrix = cam.matrix();
    sc.pose.docking = pose::DockingGeometry{};
    const auto results = runThrough(sc, frames);
    ASSERT_EQ(results.size(), frames.size());
    for (std::size_t k = 0; k < results.size(); ++k) {
        const auto& res = *results[k];
        ASSERT_EQ(res.state, FrameState::ValidPose) << k;
        ASSERT_EQ(res.poses.size(), 1U);
        EXPECT_EQ(res.poses[0].payload, "DAH-pattern");
        EXPECT_NEAR(res.poses[0].pose.camera_from_target.translation[2], 200 - 10.0 * static_cast<double>(k), 1.0);
        ASSERT_TRUE(res.poses[0].docking.has_value());
        // After the first frame, the tracker seeds from the previous frame's pose.
        if (k > 0) { EXPECT_EQ(res.poses[0].pose.seed, pose::PoseSeed::Previous) << k; }
        EXPECT_GE(res.latencyMs(), res.detectMs());
    }
}

// Intrinsics made for one image size never pose a frame of another (a live resolution change
// with the old calibration still active): such frames are read, without a pose or a camera.
TEST(FramePipeline, AFrameOfAnotherSizeThanTheCalibrationsGetsNoPose) {
    marker::MarkerRequest r;
    r.payload = "DAH-pattern";
    const auto m = marker::buildMarker(r).value();
    sim::CameraModel cam;
    cam.fx = cam.fy = 900;
    sim::SceneOptions so;
    so.noise_sigma = 2;
    const cv::Mat full = sim::renderScene(m, cam, sim::facingPose(200, 10, 5, 0), so).value().image;
    cv::Mat cropped = full(cv::Rect(0, 0, full.cols - 64, full.rows)).clone(); // the pattern is left of the cut
    StreamConfig sc = simStream(10);
    sc.pose.camera->matrix = cam.matrix();
    sc.pose.image_size = full.size();
    const auto results = runThrough(sc, {full, cropped, full});
    ASSERT_EQ(results.size(), 3U);
    EXPECT_EQ(results[0]->state, FrameState::ValidPose);
    EXPECT_TRUE(results[0]->camera.has_value());
    EXPECT_EQ(results[1]->state, FrameState::Read) << "posed with intrinsics of another size";
    EXPECT_FALSE(results[1]->camera.has_value());
    EXPECT_EQ(results[2]->state, FrameState::ValidPose);
}

// The ids+registry read follows the registry handed to the running pipeline: a pattern whose two
// Data Matrix regions are covered reads only once its payload is registered, and no longer once
// the registry is taken away.
TEST(FramePipeline, ARegistryGivenWhileRunningIsTakenUpByEveryWorker) {
    marker::MarkerRequest r;
    r.payload = "ST-042/DOCK";
    const auto m = marker::buildMarker(r).value();
    sim::SceneOptions so;
    so.seed = 7;
    so.noise_sigma = 2;
    so.covered_quads = {"box_top_left", "box_bottom_right"};
    const cv::Mat image = sim::renderScene(m, sim::CameraModel{}, sim::facingPose(220, 5, 3, 4), so).value().image;

    RecordingSink sink;
    PipelineOptions o;
    o.workers = 2;
    FramePipeline pipeline(o, sink);
    StreamConfig sc = simStream(8);
    sc.pose.tracks.enabled = false; // the registry alone decides (tracking would carry reads on)
    const auto id = pipeline.addStream(sc);
    std::uint64_t next = 0;
    auto readsOfBatch = [&](int n) {
        const std::size_t before = sink.results().size();
        for (int k = 0; k < n; ++k)
            pipeline.submit(id, simFrame(image, next++));
        pipeline.drain();
        int reads = 0;
        const auto results = sink.results();
        for (std::size_t k = before; k < results.size(); ++k) {
            if (results[k]->detection.patterns.empty()) continue;
            EXPECT_EQ(results[k]->detection.patterns[0].payload, "ST-042/DOCK");
            EXPECT_EQ(results[k]->detection.patterns[0].read_by, detect::ReadBy::IdsRegistry);
            ++reads;
        }
        return reads;
    };
    EXPECT_EQ(readsOfBatch(4), 0); // no registry: the two ArUco ids alone are no read
    pipeline.setRegistry(std::make_shared<const detect::MarkerRegistry>(
        detect::MarkerRegistry::build({"OTHER-1", "ST-042/DOCK"}, marker::kDefaultIdCount).value()));
    EXPECT_EQ(readsOfBatch(6), 6); // both workers: every frame
    pipeline.setRegistry(nullptr);
    EXPECT_EQ(readsOfBatch(4), 0);
}

// The tracked read runs in the ordered stage: once the pattern is read, frames whose Data Matrix
// regions are covered continue it with a valid pose; with the path off they are no-reads.
TEST(FramePipeline, TrackedReadsContinueAPatternThroughCoveredFramesInOrder) {
    marker::MarkerRequest r;
    r.payload = "ST-042/DOCK";
    const auto m = marker::buildMarker(r).value();
    std::vector<cv::Mat> frames;
    for (int k = 0; k < 10; ++k) {
        sim::SceneOptions so;
        so.seed = static_cast<std::uint32_t>(k + 1);
        so.noise_sigma = 2;
        if (k >= 3) so.covered_quads = {"box_top_left", "box_bottom_right"};
        frames.push_back(
            sim::renderScene(m, sim::CameraModel{}, sim::facingPose(260 - 2.0 * k, 6, 3, 2), so).value().image);
    }
    for (const bool tracked : {true, false}) {
        StreamConfig sc = simStream(frames.size());
        sc.pose.tracks.enabled = tracked;
        const auto results = runThrough(sc, frames);
        ASSERT_EQ(results.size(), frames.size());
        for (std::size_t k = 0; k < results.size(); ++k) {
            const auto& res = *results[k];
            if (k >= 3 && !tracked) {
                EXPECT_EQ(res.state, FrameState::NoRead) << k;
                continue;
            }
            ASSERT_EQ(res.state, FrameState::ValidPose) << k << " tracked " << tracked;
            ASSERT_EQ(res.detection.patterns.size(), 1U);
            ASSERT_EQ(res.poses.size(), 1U);
            EXPECT_EQ(res.detection.patterns[0].payload, "ST-042/DOCK");
            EXPECT_EQ(res.detection.patterns[0].read_by, k < 3 ? detect::ReadBy::DataMatrix : detect::ReadBy::Tracked);
            EXPECT_NEAR(res.poses[0].pose.camera_from_target.translation[2], 260 - 2.0 * static_cast<double>(k), 3.0);
        }
    }
}
