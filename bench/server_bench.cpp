// fima-server-bench: capture-to-client latency of the running reader service (`fima serve`'s own
// wiring: ReaderService with the simulated IR camera at 60 fps, 1280x720) for a Modbus poller and
// for stream subscribers, with 1 and with 16 stream clients, against the single-frame detection
// time measured in the same run; and the resident memory of the process.
//
// Times come from the service's result bus (the frame's steady-clock capture time, the start and end
// of its detection, keyed by the result sequence); clients record the steady time at which each
// result reaches them:
//   - a stream subscriber (fima::stream_client, one thread each) when its RESULT is decoded;
//   - a Modbus poller (libmodbus, FC04 of the whole result block every 0.25 ms by default) when it first
//     sees a new sequence number (a PLC's own polling period adds to this; see docs/modbus.md).
// Per frame and client: capture -> client (the simulated camera's capture time is the start of its
// rendering, ~3 ms, where a real camera's exposure and readout would be), arrival -> client (from
// the moment the frame is in the reader: a real camera's buffer dequeued), what the service adds
// (arrival -> client minus the frame's own detection time) and emission -> client (delivery alone:
// bus, encoding, TCP). Per frame, from the service's timestamps: the queue, the detection, the wait
// for the frames before it, and the ordered stage (tracked reads, pose). Each configuration runs in a
// child process of its own, so that resident memory is that configuration's alone (clients included:
// they are threads of it). Goal (issue 7), read strictly: what the service adds to a frame's own
// detection time within 2 ms at p99, and arrival -> client p99 within the median detection + 2 ms.
// Last, the time one session takes to encode a RESULT, for the cost of many subscribers.
// Then the cameras tables (issue 24): 1, 2 and 4 cameras at 60 fps each on the same service, one
// stream subscriber of every camera and one Modbus poller per camera (its unit id): per camera,
// the results it delivered a second, the frames the pipeline dropped, and arrival -> client at
// p50 / p99. Twice: simulated cameras (each renders its frames, 5 ms of CPU a frame: four take
// more than a core on their own), and replays of a second of each camera's approach kept decoded
// in memory (--replay-cache-mb), whose frames cost the reader nothing to get, as a V4L2 camera's
// DMA buffers do: the reader's own cost.
// Usage: fima_server_bench [--seconds S] [--modbus-poll-us U] [--no-cameras | --only-cameras]
// (S: each configuration, default 20; U: the Modbus poller's period, default 250 us)
#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>
#include <vector>

#include <modbus.h>
#include <spdlog/spdlog.h>

#include <boost/asio/io_context.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "app/reader_service.hpp"
#include "bench/bench_support.hpp"
#include "client/stream_client.hpp"
#include "core/calib/calibration.hpp"
#include "core/pose/pose.hpp"
#include "protocol/stream_frame.hpp"
#include "protocol/stream_messages.hpp"
#include "server/camera/replay_source.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/light/simulated_light.hpp"
#include "server/net/reader_result_from_frame.hpp"

using namespace fima;
using Clock = std::chrono::steady_clock;
using bench::percentile;
using bench::residentMb;

namespace {

constexpr int kMaxCameras = 4;

// A result's key across cameras: each camera numbers its own results.
std::uint64_t resultKey(int camera, std::uint32_t sequence) {
    return (static_cast<std::uint64_t>(camera) << 32) | sequence;
}

// Arrival times of results at one client, by result key.
struct Arrivals {
    std::mutex mutex;
    std::vector<std::pair<std::uint64_t, Clock::time_point>> seen;
    void add(int camera, std::uint32_t sequence) {
        const auto now = Clock::now();
        const std::lock_guard lock(mutex);
        seen.emplace_back(resultKey(camera, sequence), now);
    }
};

struct P50P99 {
    double p50 = 0, p99 = 0;
};
P50P99 spread(const std::vector<double>& v) { return {percentile(v, 0.5), percentile(v, 0.99)}; }

struct Latency {     // ms, from points of each frame to its arrival at one kind of client
    P50P99 capture;  // the frame's capture time (start of exposure)
    P50P99 arrival;  // the frame entered the pipeline (a real camera's buffer dequeued)
    P50P99 added;    // arrival -> client minus that frame's own detection time: what the service adds
    P50P99 emission; // the pipeline emitted it (in order, pose done): delivery alone
};

struct Stages {     // ms, per frame, from the service's own timestamps (the result bus)
    P50P99 queue;   // arrival -> a worker starts on it
    P50P99 detect;  // the detector
    P50P99 order;   // detection end -> the frames before it emitted (and the pipeline's lock)
    P50P99 ordered; // the ordered stage: tracked reads, pose (IPPE + LM seeded by the last frame)
};

struct PerCamera { // one camera of a run with several
    double results_per_s = 0;
    std::uint64_t dropped = 0; // gaps in its sequence: frames the pipeline dropped
    P50P99 stream, modbus;     // arrival -> client
};

struct Figures { // trivially copyable: it crosses a pipe from the child that measured it
    int stream_clients = 0;
    int cameras = 1;
    PerCamera camera[kMaxCameras];
    std::size_t frames = 0;
    Stages stages;
    Latency stream, modbus;
    std::uint64_t stream_results = 0, stream_dropped = 0;
    double rss_mb = 0;
};

enum class Source { Simulated, Replay };

Figures runOnce(int stream_clients, int cameras, Source source, double seconds, int modbus_poll_us);

// Runs one configuration in a child process and returns its figures (nothing if it failed).
std::optional<Figures> runInChild(int stream_clients, int cameras, Source source, double seconds, int modbus_poll_us) {
    int fds[2];
    if (pipe(fds) != 0) return std::nullopt;
    std::fflush(stdout);
    const pid_t pid = fork();
    if (pid < 0) return std::nullopt;
    if (pid == 0) {
        close(fds[0]);
        const Figures f = runOnce(stream_clients, cameras, source, seconds, modbus_poll_us);
        const bool written = write(fds[1], &f, sizeof f) == static_cast<ssize_t>(sizeof f);
        _exit(written ? 0 : 1);
    }
    close(fds[1]);
    Figures f;
    const bool got = read(fds[0], &f, sizeof f) == static_cast<ssize_t>(sizeof f);
    close(fds[0]);
    int status = 0;
    waitpid(pid, &status, 0);
    if (!got || !WIFEXITED(status) || WEXITSTATUS(status) != 0) return std::nullopt;
    return f;
}

// A replay folder of camera k's approach (its own payload and path), as `fima simulate` writes it:
// one second at 60 fps.
bool writeReplay(const std::filesystem::path& folder, int camera) {
    server::SimulatedCameraOptions o;
    o.payload = "BAY-" + std::to_string(camera);
    o.paced = false;
    o.path.far_offset_mm = {40.0 - 20 * camera, 10.0 - 5 * camera};
    o.path.far_yaw_deg = 25.0 - 12 * camera;
    server::SimulatedLight light;
    server::LightState ls;
    ls.enabled = true;
    ls.brightness = 0.8;
    if (!light.apply(ls)) return false;
    server::SimulatedCamera cam(o, &light);
    std::filesystem::create_directories(folder);
    std::ofstream lines(folder / server::kReplayMetadataFile);
    for (int k = 0; k < 60; ++k) {
        auto frame = cam.renderAt(3.0 + k / 60.0); // into the approach: the pattern in view
        if (!frame) return false;
        char name[32];
        std::snprintf(name, sizeof name, "frame-%06d.png", k);
        if (!cv::imwrite((folder / name).string(), frame->gray)) return false;
        lines << nlohmann::json{{"file", name}, {"time_ms", k * 1000.0 / 60}}.dump() << '\n';
    }
    lines << std::flush;
    std::ofstream(folder / "calibration.json") << calib::calibrationJson(calib::calibrationOfModel(o.camera)).dump();
    return static_cast<bool>(lines);
}

Figures runOnce(int stream_clients, int cameras, Source source, double seconds, int modbus_poll_us) {
    const auto dir = std::filesystem::temp_directory_path() / ("fima-server-bench-" + std::to_string(getpid()));
    std::filesystem::create_directories(dir);
    app::ServeOptions o;
    o.db = (dir / "fima.db").string();
    if (source == Source::Simulated) {
        o.cameras.assign(static_cast<std::size_t>(cameras), "sim");
    } else {
        for (int k = 1; k <= cameras; ++k) {
            const auto folder = dir / ("camera" + std::to_string(k));
            if (!writeReplay(folder, k)) {
                std::fprintf(stderr, "fima_server_bench: cannot write the replay of camera %d\n", k);
                return {};
            }
            o.cameras.push_back(folder.string());
        }
        o.replay_loop = true;
        o.replay_cache_mb = 128; // a second of 1280x720: 55 MB
    }
    o.modbus_port = 0;
    o.stream_port = 0;
    o.web_port = 0; // any free port: the web UI runs, unwatched
    o.status_interval = std::chrono::seconds(3600);

    boost::asio::io_context io;
    app::ReaderService service(io, o);
    if (auto s = service.start(); !s) {
        std::fprintf(stderr, "fima_server_bench: cannot start the service: %s\n", s.error().message.c_str());
        return {}; // no frames: the caller reports the failure
    }

    // Capture time and detection time of every result, from the service's own bus.
    struct Truth {
        Clock::time_point capture, submitted, detect_start, detect_end, ordered, emitted;
    };
    std::mutex truth_mutex;
    std::map<std::uint64_t, Truth> truth;
    std::atomic<bool> measuring{false};
    const std::shared_ptr<server::Subscription> tap = service.results().subscribe(256);
    std::atomic<bool> stop{false};
    std::thread tap_thread([&] {
        while (!stop) {
            const server::ResultPtr r = tap->pop(std::chrono::milliseconds(50));
            if (!r || !measuring) continue;
            const std::lock_guard lock(truth_mutex);
            truth[resultKey(r->camera_number, static_cast<std::uint32_t>(r->sequence))] = {
                r->frame.capture_time, r->submitted, r->detect_start, r->detect_end, r->ordered, r->emitted};
        }
    });

    std::thread io_thread([&] { io.run(); });
    std::vector<std::unique_ptr<Arrivals>> stream_arrivals;
    std::vector<std::thread> threads;
    std::atomic<std::uint64_t> stream_results{0}, stream_dropped{0};
    for (int k = 0; k < stream_clients; ++k) {
        stream_arrivals.push_back(std::make_unique<Arrivals>());
        threads.emplace_back([&, a = stream_arrivals.back().get()] {
            protocol::stream::StreamClient c;
            if (auto e = c.connect("127.0.0.1", static_cast<std::uint16_t>(service.streamPort()))) {
                std::fprintf(stderr, "stream client: %s\n", e->message.c_str());
                return;
            }
            if (auto e = c.subscribe({})) return;
            while (!stop) {
                auto ev = c.receive();
                if (const auto* m = std::get_if<protocol::stream::ResultMessage>(&ev)) {
                    if (measuring) {
                        a->add(m->camera ? m->camera->number : 1, m->result.sequence);
                        ++stream_results;
                        stream_dropped += m->dropped;
                    }
                } else if (std::holds_alternative<protocol::stream::ClientError>(ev)) {
                    return;
                }
            }
        });
    }
    // One poller per camera, each addressing its camera's unit id.
    std::vector<std::unique_ptr<Arrivals>> modbus_arrivals;
    for (int camera = 1; camera <= cameras; ++camera) {
        modbus_arrivals.push_back(std::make_unique<Arrivals>());
        threads.emplace_back([&, camera, a = modbus_arrivals.back().get()] {
            modbus_t* ctx = modbus_new_tcp("127.0.0.1", service.modbusPort());
            if (ctx == nullptr || modbus_set_slave(ctx, camera) != 0 || modbus_connect(ctx) != 0) {
                std::fprintf(stderr, "modbus poller: cannot connect\n");
                if (ctx != nullptr) modbus_free(ctx);
                return;
            }
            std::uint16_t regs[77];
            std::uint32_t last = 0;
            while (!stop) {
                if (modbus_read_input_registers(ctx, 0, 77, regs) == 77) {
                    const std::uint32_t seq = (std::uint32_t{regs[2]} << 16) | regs[3];
                    if (seq != last && measuring) a->add(camera, seq);
                    last = seq;
                }
                std::this_thread::sleep_for(std::chrono::microseconds(modbus_poll_us));
            }
            modbus_close(ctx);
            modbus_free(ctx);
        });
    }

    std::this_thread::sleep_for(std::chrono::seconds(2)); // warm-up: connections, tracking lock
    measuring = true;
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    measuring = false;
    std::this_thread::sleep_for(std::chrono::milliseconds(200)); // the last results arrive
    Figures f;
    f.rss_mb = residentMb();
    stop = true;
    io.stop();
    for (auto& t : threads)
        t.join();
    tap_thread.join();
    io_thread.join();
    service.stop();
    std::filesystem::remove_all(dir);

    const std::lock_guard lock(truth_mutex);
    using Ms = std::chrono::duration<double, std::milli>;
    auto ms = [](Clock::duration d) { return Ms(d).count(); };
    std::vector<double> queue, detect, order, ordered;
    for (const auto& [seq, t] : truth) {
        queue.push_back(ms(t.detect_start - t.submitted));
        detect.push_back(ms(t.detect_end - t.detect_start));
        order.push_back(ms(t.ordered - t.detect_end));
        ordered.push_back(ms(t.emitted - t.ordered));
    }
    f.stream_clients = stream_clients;
    f.cameras = cameras;
    f.frames = truth.size();
    f.stages = {spread(queue), spread(detect), spread(order), spread(ordered)};
    auto fill = [&](const std::vector<const Arrivals*>& clients, Latency& l, int only_camera = 0) {
        std::vector<double> capture, arrival, added, emission;
        for (const Arrivals* a : clients) {
            for (const auto& [key, at] : a->seen) {
                if (only_camera != 0 && static_cast<int>(key >> 32) != only_camera) continue;
                const auto it = truth.find(key);
                if (it == truth.end()) continue;
                const Truth& t = it->second;
                capture.push_back(ms(at - t.capture));
                arrival.push_back(ms(at - t.submitted));
                added.push_back(ms(at - t.submitted) - ms(t.detect_end - t.detect_start));
                emission.push_back(ms(at - t.emitted));
            }
        }
        l = {spread(capture), spread(arrival), spread(added), spread(emission)};
    };
    std::vector<const Arrivals*> streams;
    streams.reserve(stream_arrivals.size());
    for (const auto& a : stream_arrivals)
        streams.push_back(a.get());
    fill(streams, f.stream);
    fill({modbus_arrivals.front().get()}, f.modbus);
    for (int camera = 1; camera <= cameras; ++camera) {
        PerCamera& pc = f.camera[camera - 1];
        Latency stream, modbus;
        fill(streams, stream, camera);
        fill({modbus_arrivals[static_cast<std::size_t>(camera - 1)].get()}, modbus, camera);
        pc.stream = stream.arrival;
        pc.modbus = modbus.arrival;
        std::uint32_t lo = 0xFFFFFFFFU, hi = 0;
        std::uint64_t n = 0;
        for (const auto& [key, t] : truth) {
            if (static_cast<int>(key >> 32) != camera) continue;
            const auto seq = static_cast<std::uint32_t>(key);
            lo = std::min(lo, seq);
            hi = std::max(hi, seq);
            ++n;
        }
        pc.results_per_s = static_cast<double>(n) / seconds;
        pc.dropped = n == 0 ? 0 : (std::uint64_t{hi} - lo + 1) - n;
    }
    f.stream_results = stream_results;
    f.stream_dropped = stream_dropped;
    return f;
}

// Microseconds to encode one RESULT frame as a session does (the flat result of a frame with a
// pattern and a pose, every field group): the median of 21 batches of 20,000.
double resultEncodeMicros() {
    server::FrameResult f;
    f.sequence = 41;
    f.frame.wall_time_ns = 1'700'000'000'123'456'789;
    detect::PatternDetection p;
    p.payload = "DAH-pattern";
    p.id_top_right = 134;
    p.id_bottom_left = 479;
    p.found = 15;
    p.read_by = detect::ReadBy::DataMatrix;
    f.detection.patterns.push_back(p);
    server::PatternPose pp;
    pp.payload = p.payload;
    pp.pose.status = pose::PoseStatus::Valid;
    pp.pose.camera_from_target.rotation = pose::rotationFromEuler({10, -20, 30});
    pp.pose.camera_from_target.translation = {12.5, -3.25, 250};
    f.poses.push_back(pp);
    namespace ps = protocol::stream;
    ps::FrameEncoder encoder;
    std::vector<double> batches;
    std::size_t bytes = 0;
    constexpr int kPerBatch = 20000;
    for (int b = 0; b < 21; ++b) {
        const auto t0 = Clock::now();
        for (int i = 0; i < kPerBatch; ++i) {
            ps::ResultMessage m;
            m.result = server::readerResultFromFrame(f);
            m.groups = 0xFF;
            bytes += encoder.encode(ps::MessageType::Result, ps::encodePayload(m)).size();
        }
        batches.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count() / kPerBatch);
    }
    if (bytes == 0) std::printf("(nothing encoded)\n");
    return percentile(batches, 0.5);
}

int run(int argc, char** argv) {
    double seconds = 20;
    int modbus_poll_us = 250;
    bool camera_table = true;
    bool only_cameras = false;
    for (int i = 1; i < argc; ++i) {
        const std::string_view a = argv[i];
        if (a == "--seconds" && i + 1 < argc) {
            const std::string_view v = argv[++i];
            const auto r = std::from_chars(v.data(), v.data() + v.size(), seconds);
            if (r.ec != std::errc{} || r.ptr != v.data() + v.size() || seconds <= 0 || seconds > 86400) {
                std::fprintf(stderr, "fima_server_bench: --seconds wants a number in (0, 86400]\n");
                return 2;
            }
        } else if (a == "--modbus-poll-us" && i + 1 < argc) {
            const std::string_view v = argv[++i];
            const auto r = std::from_chars(v.data(), v.data() + v.size(), modbus_poll_us);
            if (r.ec != std::errc{} || r.ptr != v.data() + v.size() || modbus_poll_us < 50 ||
                modbus_poll_us > 1000000) {
                std::fprintf(stderr, "fima_server_bench: --modbus-poll-us wants 50..1000000\n");
                return 2;
            }
        } else if (a == "--no-cameras") {
            camera_table = false;
        } else if (a == "--only-cameras") {
            only_cameras = true;
        } else {
            std::fprintf(
                stderr,
                "usage: fima_server_bench [--seconds S] [--modbus-poll-us U] [--no-cameras | --only-cameras]\n");
            return 2;
        }
    }
    spdlog::set_level(spdlog::level::warn);
    std::printf("fima server bench: simulated IR camera 1280x720 at 60 fps, %.0f s per configuration, %u cores, "
                "Modbus poll every %d us; ms, p50 / p99\n\n",
                seconds, std::thread::hardware_concurrency(), modbus_poll_us);
    std::vector<Figures> runs;
    bool ok = true;
    for (const int clients : {1, 16}) {
        if (only_cameras) break;
        const auto f = runInChild(clients, 1, Source::Simulated, seconds, modbus_poll_us);
        if (!f || f->frames == 0) {
            std::fprintf(stderr, "fima_server_bench: the run with %d stream clients failed\n", clients);
            ok = false;
            continue;
        }
        runs.push_back(*f);
    }
    auto cell = [](const P50P99& v) {
        char text[32];
        std::snprintf(text, sizeof text, "%.2f / %.2f", v.p50, v.p99);
        return std::string(text);
    };
    std::printf(
        "| stream clients | frames | queue | detection | wait for earlier frames | ordered stage (pose) | RSS MB |\n"
        "|---|---|---|---|---|---|---|\n");
    for (const Figures& f : runs)
        std::printf("| %d | %zu | %s | %s | %s | %s | %.0f |\n", f.stream_clients, f.frames,
                    cell(f.stages.queue).c_str(), cell(f.stages.detect).c_str(), cell(f.stages.order).c_str(),
                    cell(f.stages.ordered).c_str(), f.rss_mb);
    std::printf("\n| stream clients | client | capture -> client | arrival -> client | added by the service | "
                "emission -> client |\n|---|---|---|---|---|---|\n");
    for (const Figures& f : runs)
        for (const auto& [name, l] : {std::pair<const char*, const Latency&>{"stream", f.stream},
                                      std::pair<const char*, const Latency&>{"Modbus", f.modbus}})
            std::printf("| %d | %s | %s | %s | %s | %s |\n", f.stream_clients, name, cell(l.capture).c_str(),
                        cell(l.arrival).c_str(), cell(l.added).c_str(), cell(l.emission).c_str());
    std::printf("\n");
    for (const Figures& f : runs) {
        // The goal two ways: per frame (what the service adds to that frame's own detection, p99)
        // and as a whole (arrival -> client p99 against the median detection time + 2 ms).
        const double budget = f.stages.detect.p50 + 2.0;
        auto verdict = [](bool met) { return met ? "met" : "MISSED"; };
        std::printf("%d stream clients: %llu results delivered, %llu dropped; added by the service p99 <= 2 ms: "
                    "stream %s, Modbus %s; arrival -> client p99 <= detection p50 + 2 ms = %.2f ms: stream %s, "
                    "Modbus %s; RSS < 150 MB: %s\n",
                    f.stream_clients, static_cast<unsigned long long>(f.stream_results),
                    static_cast<unsigned long long>(f.stream_dropped), verdict(f.stream.added.p99 <= 2.0),
                    verdict(f.modbus.added.p99 <= 2.0), budget, verdict(f.stream.arrival.p99 <= budget),
                    verdict(f.modbus.arrival.p99 <= budget), verdict(f.rss_mb < 150));
    }
    const double encode_us = only_cameras ? 0.0 : resultEncodeMicros();
    std::printf("RESULT encoding (every session encodes its own frame): %.2f us per subscriber and frame, %.1f us "
                "for 16\n",
                encode_us, 16 * encode_us);
    if (!camera_table) return ok ? 0 : 1;

    // A poller per camera, each every 1 ms at most: four at 250 us would be 16,000 requests a second
    // on the same two cores, more than a plant's PLCs ask.
    const int camera_poll_us = std::max(modbus_poll_us, 1000);
    for (const Source source : {Source::Simulated, Source::Replay}) {
        std::printf("\nSeveral cameras, %s, 60 fps each: one stream subscriber of every camera, a Modbus "
                    "poller per camera (its unit id, every %d us); per camera, arrival -> client ms p50 / p99\n\n"
                    "| cameras | camera | results/s | dropped by the pipeline | stream | Modbus | RSS MB |\n"
                    "|---|---|---|---|---|---|---|\n",
                    source == Source::Simulated
                        ? "simulated (each renders its frames)"
                        : "replays kept decoded in memory (frames cost the reader nothing to get)",
                    camera_poll_us);
        for (const int cameras : {1, 2, 4}) {
            const auto f = runInChild(1, cameras, source, seconds, camera_poll_us);
            if (!f || f->frames == 0) {
                std::fprintf(stderr, "fima_server_bench: the run with %d cameras failed\n", cameras);
                ok = false;
                continue;
            }
            double slowest = 1e9, fastest = 0;
            for (int k = 0; k < f->cameras; ++k) {
                const PerCamera& pc = f->camera[k];
                slowest = std::min(slowest, pc.results_per_s);
                fastest = std::max(fastest, pc.results_per_s);
                std::printf("| %d | %d | %.1f | %llu | %s | %s | %.0f |\n", f->cameras, k + 1, pc.results_per_s,
                            static_cast<unsigned long long>(pc.dropped), cell(pc.stream).c_str(),
                            cell(pc.modbus).c_str(), f->rss_mb);
            }
            std::printf("| %d | fairness (slowest / fastest camera) | %.2f | | | | |\n", f->cameras,
                        fastest > 0 ? slowest / fastest : 0.0);
        }
    }
    return ok ? 0 : 1;
}

} // namespace

int main(int argc, char** argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception& e) { std::fprintf(stderr, "fima_server_bench: %s\n", e.what()); }
    return 1;
}
