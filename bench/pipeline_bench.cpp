// fima-pipeline-bench: throughput and latency of the frame pipeline on replayed frames.
// 1280x720 synthetic IR frames of a DAH docking approach are replayed into the pipeline:
//   - throughput: as fast as they are taken (a queue deep enough to drop nothing), fps;
//   - latency: paced at the camera's 60 fps (or 90% of the throughput, if lower), capture-to-
//     result latency (median, p99) against the single-frame detection time;
// with 1 and 2 workers, and the ratios the issue asks for. Then several cameras (1, 2 and 4
// streams, each fed by its own thread at 60 fps, as the capture loops feed the pipeline) on the
// shared workers: each camera's output rate, latency and drops, and how evenly the workers served
// them. `--soak SECONDS` then runs 2 workers at 60 fps for that long and prints the resident
// memory at the start and the end.
// Usage: fima_pipeline_bench [--frames N] [--camera-seconds S] [--soak SECONDS]
#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <exception>
#include <fstream>
#include <string>
#include <string_view>
#include <thread>
#include <unistd.h>
#include <vector>

#include "bench/bench_support.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "server/pipeline/frame_pipeline.hpp"
#include "server/pipeline/result_bus.hpp"

using namespace fima;
using namespace fima::server;
using fima::bench::residentMb;

namespace {

std::vector<cv::Mat> approachFrames(int count) {
    marker::MarkerRequest r;
    r.payload = "DAH-pattern";
    const auto m = marker::buildMarker(r).value();
    sim::CameraModel cam;
    cam.fx = cam.fy = 900;
    std::vector<cv::Mat> frames;
    for (int k = 0; k < count; ++k) {
        const double f = static_cast<double>(k) / std::max(1, count - 1);
        sim::SceneOptions so;
        so.seed = static_cast<std::uint32_t>(k + 1);
        so.blur_sigma_px = 0.8;
        so.noise_sigma = 2.5;
        so.falloff = 0.3;
        so.background = static_cast<sim::Background>(k % 4);
        const auto scene = sim::renderScene(m, cam, sim::facingPose(250 - 150 * f, 15 * (1 - f), 5, 0), so);
        if (scene) frames.push_back(scene->image);
    }
    return frames;
}

struct Run {
    double fps = 0;
    StreamStats stats;
};

// Replays `frames` (cycled) `total` times into a fresh pipeline; `rate` 0 = as fast as possible.
Run replay(const std::vector<cv::Mat>& frames, int workers, int total, double rate, std::size_t capacity) {
    ResultBus bus;
    PipelineOptions o;
    o.workers = workers;
    FramePipeline pipeline(o, bus);
    StreamConfig sc;
    sc.name = "replay";
    sc.queue_capacity = capacity;
    pose::CameraIntrinsics intr;
    intr.matrix = {900, 0, 639.5, 0, 900, 359.5, 0, 0, 1};
    sc.pose.camera = intr;
    const auto id = pipeline.addStream(sc);
    const auto t0 = SteadyClock::now();
    for (int i = 0; i < total; ++i) {
        if (rate > 0) std::this_thread::sleep_until(t0 + std::chrono::duration<double>(i / rate));
        Frame f;
        f.source_id = "replay";
        f.source_sequence = static_cast<std::uint64_t>(i);
        f.capture_time = SteadyClock::now();
        f.gray = frames[static_cast<std::size_t>(i) % frames.size()];
        pipeline.submit(id, std::move(f));
    }
    pipeline.drain();
    Run r;
    r.fps = total / std::chrono::duration<double>(SteadyClock::now() - t0).count();
    r.stats = pipeline.stats(id);
    return r;
}

// `cameras` streams on one pipeline of `workers`, each fed by its own thread at `rate` fps for
// `seconds` with the deployed queue (2 frames): every camera's stats.
std::vector<StreamStats> replayCameras(const std::vector<cv::Mat>& frames, int workers, int cameras, double rate,
                                       double seconds) {
    ResultBus bus;
    PipelineOptions o;
    o.workers = workers;
    FramePipeline pipeline(o, bus);
    std::vector<FramePipeline::StreamId> ids;
    for (int c = 0; c < cameras; ++c) {
        StreamConfig sc;
        sc.name = "camera" + std::to_string(c + 1);
        pose::CameraIntrinsics intr;
        intr.matrix = {900, 0, 639.5, 0, 900, 359.5, 0, 0, 1};
        sc.pose.camera = intr;
        ids.push_back(pipeline.addStream(sc));
    }
    const auto t0 = SteadyClock::now();
    const int total = static_cast<int>(rate * seconds);
    std::vector<std::thread> feeders;
    feeders.reserve(static_cast<std::size_t>(cameras));
    for (int c = 0; c < cameras; ++c) {
        feeders.emplace_back([&, c] {
            // Each camera starts a fraction of a frame after the last, as unsynchronised cameras do.
            const auto start = t0 + std::chrono::duration<double>(c / (rate * cameras));
            for (int i = 0; i < total; ++i) {
                std::this_thread::sleep_until(start + std::chrono::duration<double>(i / rate));
                Frame f;
                f.source_id = "camera" + std::to_string(c + 1);
                f.source_sequence = static_cast<std::uint64_t>(i);
                f.capture_time = SteadyClock::now();
                f.gray = frames[static_cast<std::size_t>(i + 15 * c) % frames.size()];
                pipeline.submit(ids[static_cast<std::size_t>(c)], std::move(f));
            }
        });
    }
    for (auto& t : feeders)
        t.join();
    pipeline.drain();
    std::vector<StreamStats> out;
    out.reserve(ids.size());
    for (const auto id : ids)
        out.push_back(pipeline.stats(id));
    return out;
}

int parseInt(std::string_view s, int fallback) {
    int v = fallback;
    const auto res = std::from_chars(s.data(), s.data() + s.size(), v);
    return res.ec == std::errc() && v > 0 ? v : fallback;
}

int run(int argc, char** argv) {
    int total = 600, soak_s = 0, camera_s = 10;
    for (int i = 1; i + 1 < argc; i += 2) {
        const std::string_view a(argv[i]);
        if (a == "--frames") total = parseInt(argv[i + 1], total);
        if (a == "--camera-seconds") camera_s = parseInt(argv[i + 1], camera_s);
        if (a == "--soak") soak_s = parseInt(argv[i + 1], 0);
    }
    const auto frames = approachFrames(60);
    std::printf("fima pipeline bench: %zu replayed 1280x720 frames of a DAH approach, %d per run, %u cores\n\n",
                frames.size(), total, std::thread::hardware_concurrency());
    std::printf("| workers | throughput fps | paced at fps | latency p50 ms | latency p99 ms | detect p50 ms | "
                "p99 / detect | dropped |\n|---|---|---|---|---|---|---|---|\n");
    double fps1 = 0, fps2 = 0, ratio_p99 = 0;
    for (int workers : {1, 2}) {
        const Run fast = replay(frames, workers, total, 0, static_cast<std::size_t>(total));
        const double pace = std::min(60.0, 0.9 * fast.fps);
        const Run paced = replay(frames, workers, total, pace, 2);
        const double detect = paced.stats.detect_ms_p50;
        std::printf("| %d | %.1f | %.1f | %.2f | %.2f | %.2f | %.2f | %llu |\n", workers, fast.fps, pace,
                    paced.stats.latency_ms_p50, paced.stats.latency_ms_p99, detect, paced.stats.latency_ms_p99 / detect,
                    static_cast<unsigned long long>(paced.stats.dropped));
        (workers == 1 ? fps1 : fps2) = fast.fps;
        if (workers == 2) ratio_p99 = paced.stats.latency_ms_p99 / detect;
    }
    std::printf("\nthroughput 2 workers / 1 worker: %.2fx (goal >= 1.8x)\n", fps2 / fps1);
    std::printf("p99 latency / single-frame detection time, 2 workers paced: %.2fx (goal < 2x)\n", ratio_p99);

    // Several cameras on the shared workers (docs/server.md, "Several cameras").
    std::printf("\n%d s per run, 60 fps per camera, 2 workers, 2 frames queued per camera:\n\n", camera_s);
    std::printf("| cameras | camera | submitted | emitted | dropped | output fps | latency p50 ms | latency p99 ms |\n"
                "|---|---|---|---|---|---|---|---|\n");
    for (int cameras : {1, 2, 4}) {
        const auto stats = replayCameras(frames, 2, cameras, 60, camera_s);
        double lo = 1e9, hi = 0;
        for (std::size_t c = 0; c < stats.size(); ++c) {
            const StreamStats& st = stats[c];
            const double fps = static_cast<double>(st.emitted) / camera_s;
            lo = std::min(lo, fps);
            hi = std::max(hi, fps);
            std::printf("| %d | %zu | %llu | %llu | %llu | %.1f | %.2f | %.2f |\n", cameras, c + 1,
                        static_cast<unsigned long long>(st.submitted), static_cast<unsigned long long>(st.emitted),
                        static_cast<unsigned long long>(st.dropped), fps, st.latency_ms_p50, st.latency_ms_p99);
        }
        std::printf("| %d | fairness (slowest / fastest camera's output) | | | | %.2f | | |\n", cameras,
                    hi > 0 ? lo / hi : 0.0);
    }

    if (soak_s > 0) {
        const double start_mb = residentMb();
        ResultBus bus;
        PipelineOptions o;
        o.workers = 2;
        FramePipeline pipeline(o, bus);
        StreamConfig sc;
        sc.name = "soak";
        const auto id = pipeline.addStream(sc);
        auto sub = bus.subscribe(64);
        const auto t0 = SteadyClock::now();
        double first_minute_mb = 0;
        for (int i = 0; std::chrono::duration<double>(SteadyClock::now() - t0).count() < soak_s; ++i) {
            std::this_thread::sleep_until(t0 + std::chrono::duration<double>(i / 60.0));
            Frame f;
            f.source_id = "soak";
            f.capture_time = SteadyClock::now();
            f.gray = frames[static_cast<std::size_t>(i) % frames.size()];
            pipeline.submit(id, std::move(f));
            while (sub->tryPop()) {}
            if (i == 60 * 60) first_minute_mb = residentMb();
        }
        pipeline.drain();
        const auto st = pipeline.stats(id);
        std::printf("\nsoak %d s at 60 fps, 2 workers: %llu frames, %llu dropped; resident %.1f MB at start, %.1f MB "
                    "after the first minute, %.1f MB at the end\n",
                    soak_s, static_cast<unsigned long long>(st.submitted), static_cast<unsigned long long>(st.dropped),
                    start_mb, first_minute_mb, residentMb());
    }
    return 0;
}

} // namespace

int main(int argc, char** argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception& e) { std::fprintf(stderr, "fima_pipeline_bench: %s\n", e.what()); }
    return 1;
}
