// The reader's metrics for Prometheus (`GET /metrics`, docs/fleet.md "Prometheus"): what they are
// (ReaderMetrics, a value the service fills from what it already computes), how results are
// accumulated into histograms and failure counts (ResultMetrics), and their exposition
// (renderReaderMetrics, over web/metrics_exposition.hpp).
//
// Labels have bounded cardinality: `camera` ("1".."4") and `camera_name` per camera, `reason` of
// a failure (three codes), `version` of the build. No payload, station name or other text a frame
// or a client brings ever becomes a label or a value: that belongs in the stream and the event log.
// Thread-safety: ResultMetrics is thread-safe (observe() from the service's io thread, snapshot()
// from a web worker); ReaderMetrics is a value type; the functions are reentrant.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "server/pipeline/frame_pipeline.hpp"
#include "server/pipeline/frame_result.hpp"
#include "web/metrics_exposition.hpp"

namespace fima::web {

// The no-read page's reasons (server/pipeline/no_read_buffer.hpp noReadCode), in this order.
inline constexpr std::array<std::string_view, 3> kFailureReasons{"no_marker", "no_pattern", "pose_not_valid"};
// Seconds: 1 ms to 1 s around a 60 fps frame time (16.7 ms).
inline constexpr std::array<double, 13> kLatencyBuckets{0.001, 0.002, 0.005, 0.01, 0.0167, 0.025, 0.035,
                                                        0.05,  0.075, 0.1,   0.25, 0.5,    1.0};

// One camera's results, accumulated: capture-to-result and detection times, failures by reason.
class ResultMetrics {
  public:
    ResultMetrics();
    void observe(const server::FrameResult& r); // a few atomic and mutex-guarded additions
    struct Snapshot {
        HistogramSnapshot latency;   // capture to result, seconds
        HistogramSnapshot detection; // the detector alone, seconds
        std::array<std::uint64_t, kFailureReasons.size()> failures{};
        std::uint64_t observed = 0;
    };
    [[nodiscard]] Snapshot snapshot() const;

  private:
    Histogram latency_;
    Histogram detection_;
    std::array<std::atomic<std::uint64_t>, kFailureReasons.size()> failures_{};
    std::atomic<std::uint64_t> observed_{0};
};

struct CameraMetrics {
    int number = 1;
    std::string name;
    server::StreamStats stream;       // the pipeline's counts of this camera's stream
    std::uint64_t skipped_frames = 0; // frames the camera skipped (corrupt, short)
    ResultMetrics::Snapshot results;
    // From /api/status's camera object (applyStatus): the same values the web UI shows.
    bool ready = false;
    bool fault = false;
    bool camera_lost = false; // camera_state "lost"
    bool image_degraded = false;
    bool calibration_mismatch = false;
    bool light_fault = false; // the configured light is not driven
    bool light_on = false;
    std::optional<double> light_brightness; // 0..1; none where the reader does not set it (a replay)
    double exposure_us = 0;
};

// The MQTT publisher's state, from /api/status's "mqtt" object (server/fleet/fleet_publisher.hpp
// status()): "state" ("connected" is connected; "off" is no publisher: no MQTT metrics at all),
// "messages_sent", "dropped" (an object of counts by reason, or one count), "reconnects"; a field
// it lacks is not exposed.
struct MqttMetrics {
    bool connected = false;
    std::optional<std::uint64_t> messages_sent;
    std::vector<std::pair<std::string, std::uint64_t>> messages_dropped; // by reason ("" when one count)
    std::optional<std::uint64_t> reconnects;
};

struct ReaderMetrics {
    std::string version;
    std::vector<CameraMetrics> cameras;
    double start_time_s = 0; // the wall clock at this run's start, seconds since 1970
    // From /api/status (applyStatus):
    double uptime_s = 0;
    bool store_fault = false;
    std::uint64_t modbus_clients = 0;
    std::uint64_t stream_clients = 0;
    std::optional<MqttMetrics> mqtt;
    // From the parts themselves:
    std::optional<std::uint64_t> store_bytes; // the store's file with its WAL; none when stat fails
    std::uint64_t stream_results_sent = 0;
    std::uint64_t stream_results_dropped = 0;
    std::uint64_t web_connections = 0; // open HTTP and WebSocket sessions
    std::uint64_t web_viewers = 0;     // live-view WebSockets
    std::uint64_t web_requests = 0;
    std::uint64_t results_unseen = 0; // results the accumulating feed lost (its queue full)
};

// Fills the fields marked "from /api/status" from the service's status object (its "cameras"
// array matched by "number", "uptime_s", "store", "modbus_clients", "stream_clients", "mqtt").
// Errors (invalid argument): a field missing or of another type, naming it.
[[nodiscard]] Status applyStatus(ReaderMetrics& m, const nlohmann::json& status);
// The exposition (text format 0.0.4). Errors: a rule of metrics_exposition.hpp broken (a bug).
[[nodiscard]] Expected<std::string> renderReaderMetrics(const ReaderMetrics& m);

} // namespace fima::web
