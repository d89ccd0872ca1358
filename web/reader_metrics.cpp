#include "web/reader_metrics.hpp"

#include <initializer_list>

#include "server/pipeline/no_read_buffer.hpp"

namespace fima::web {
namespace {

using nlohmann::json;

std::vector<double> latencyBounds() { return {kLatencyBuckets.begin(), kLatencyBuckets.end()}; }

Expected<bool> boolField(const json& o, const char* key, const std::string& where) {
    const auto it = o.find(key);
    if (it == o.end() || !it->is_boolean()) return invalidArgument(where + " has no boolean '" + key + "'");
    return it->get<bool>();
}

Expected<double> numberField(const json& o, const char* key, const std::string& where) {
    const auto it = o.find(key);
    if (it == o.end() || !it->is_number()) return invalidArgument(where + " has no number '" + key + "'");
    return it->get<double>();
}

// The first of `keys` that `o` holds as a whole number >= 0.
std::optional<std::uint64_t> countField(const json& o, std::initializer_list<const char*> keys) {
    for (const char* key : keys) {
        const auto it = o.find(key);
        if (it != o.end() && it->is_number_unsigned()) return it->get<std::uint64_t>();
        if (it != o.end() && it->is_number_integer() && it->get<std::int64_t>() >= 0)
            return static_cast<std::uint64_t>(it->get<std::int64_t>());
    }
    return std::nullopt;
}

std::optional<std::uint64_t> optionalCount(const json& o, const char* key) {
    if (!o.contains(key)) return std::uint64_t{0};
    return countField(o, {key});
}

Status applyCamera(CameraMetrics& c, const json& j) {
    const std::string where = "status of camera " + std::to_string(c.number);
    const auto state = j.find("camera_state");
    if (state == j.end() || !state->is_string()) return invalidArgument(where + " has no string 'camera_state'");
    const auto light = j.find("light");
    if (light == j.end() || !light->is_object()) return invalidArgument(where + " has no object 'light'");
    const std::pair<const char*, bool*> flags[] = {{"ready", &c.ready},
                                                   {"fault", &c.fault},
                                                   {"image_degraded", &c.image_degraded},
                                                   {"calibration_mismatch", &c.calibration_mismatch},
                                                   {"light_on", &c.light_on}};
    for (const auto& [key, field] : flags) {
        auto v = boolField(j, key, where);
        if (!v) return v.error();
        *field = *v;
    }
    auto exposure = numberField(j, "exposure_us", where);
    if (!exposure) return exposure.error();
    auto light_ok = boolField(*light, "ok", where + " (light)");
    if (!light_ok) return light_ok.error();
    c.camera_lost = *state == "lost";
    c.light_fault = !*light_ok;
    c.exposure_us = *exposure;
    c.light_brightness.reset();
    if (const auto b = light->find("brightness"); b != light->end() && b->is_number())
        c.light_brightness = b->get<double>();
    return Done{};
}

MetricLabels cameraLabels(const CameraMetrics& c) {
    return {{"camera", std::to_string(c.number)}, {"camera_name", c.name}};
}

double gauge(bool b) { return b ? 1.0 : 0.0; }

// One family with one sample per camera.
template <typename Value>
void perCamera(MetricsWriter& w, const ReaderMetrics& m, std::string_view name, MetricType type, std::string_view help,
               Value value) {
    w.family(name, type, help);
    for (const CameraMetrics& c : m.cameras)
        w.sample(cameraLabels(c), value(c));
}

} // namespace

ResultMetrics::ResultMetrics() : latency_(latencyBounds()), detection_(latencyBounds()) {}

void ResultMetrics::observe(const server::FrameResult& r) {
    latency_.observe(r.latencyMs() / 1000.0);
    detection_.observe(r.detectMs() / 1000.0);
    const std::string_view code = server::noReadCode(r);
    for (std::size_t i = 0; i < kFailureReasons.size(); ++i)
        if (code == kFailureReasons[i]) failures_[i].fetch_add(1, std::memory_order_relaxed);
    observed_.fetch_add(1, std::memory_order_relaxed);
}

ResultMetrics::Snapshot ResultMetrics::snapshot() const {
    Snapshot s;
    s.latency = latency_.snapshot();
    s.detection = detection_.snapshot();
    for (std::size_t i = 0; i < kFailureReasons.size(); ++i)
        s.failures[i] = failures_[i].load(std::memory_order_relaxed);
    s.observed = observed_.load(std::memory_order_relaxed);
    return s;
}

Status applyStatus(ReaderMetrics& m, const json& status) {
    if (!status.is_object()) return invalidArgument("the status is not an object");
    const auto cameras = status.find("cameras");
    if (cameras == status.end() || !cameras->is_array()) return invalidArgument("the status has no 'cameras' array");
    for (CameraMetrics& c : m.cameras) {
        const json* found = nullptr;
        for (const json& j : *cameras)
            if (j.is_object() && j.value("number", 0) == c.number) found = &j;
        if (found == nullptr) return invalidArgument("the status has no camera " + std::to_string(c.number));
        if (auto s = applyCamera(c, *found); !s) return s;
    }
    auto uptime = numberField(status, "uptime_s", "the status");
    if (!uptime) return uptime.error();
    m.uptime_s = *uptime;
    if (const auto store = status.find("store"); store != status.end() && store->is_object()) {
        auto ok = boolField(*store, "ok", "the status's store");
        if (!ok) return ok.error();
        m.store_fault = !*ok;
    }
    const auto modbus = optionalCount(status, "modbus_clients");
    const auto stream = optionalCount(status, "stream_clients");
    if (!modbus || !stream) return invalidArgument("the status's client counts are not whole numbers");
    m.modbus_clients = *modbus;
    m.stream_clients = *stream;
    m.mqtt.reset();
    const auto mqtt = status.find("mqtt");
    const auto text = [](const json& o, const char* key) {
        const auto it = o.find(key);
        return it != o.end() && it->is_string() ? it->get<std::string>() : std::string();
    };
    if (mqtt != status.end() && mqtt->is_object() && !text(*mqtt, "state").empty() && text(*mqtt, "state") != "off") {
        MqttMetrics q;
        q.connected = text(*mqtt, "state") == "connected";
        q.messages_sent = countField(*mqtt, {"messages_sent"});
        q.reconnects = countField(*mqtt, {"reconnects"});
        if (const auto dropped = mqtt->find("dropped"); dropped != mqtt->end() && dropped->is_object()) {
            for (const auto& [reason, value] : dropped->items()) {
                // Reasons are the publisher's own words: a few, bounded; anything else is left out.
                const auto n = countField(*dropped, {reason.c_str()});
                if (n && q.messages_dropped.size() < 8 && isValidLabelName(reason))
                    q.messages_dropped.emplace_back(reason, *n);
            }
        } else if (const auto n = countField(*mqtt, {"dropped"})) {
            q.messages_dropped.emplace_back("", *n);
        }
        m.mqtt = std::move(q);
    }
    return Done{};
}

Expected<std::string> renderReaderMetrics(const ReaderMetrics& m) {
    MetricsWriter w;
    using T = MetricType;
    w.family("fima_build_info", T::Gauge, "The reader's build: always 1, its version as a label.");
    w.sample({{"version", m.version}}, 1.0);
    w.family("fima_start_time_seconds", T::Gauge, "When this run of the reader started (wall clock, Unix time).");
    w.sample({}, m.start_time_s);
    w.family("fima_uptime_seconds", T::Gauge, "Seconds since this run of the reader started (monotonic clock).");
    w.sample({}, m.uptime_s);

    // Per camera: what the pipeline counted (every result, exactly).
    perCamera(w, m, "fima_frames_processed_total", T::Counter,
              "Frames the pipeline detected and published a result of.",
              [](const CameraMetrics& c) { return c.stream.emitted; });
    perCamera(w, m, "fima_reads_total", T::Counter, "Frames with a pattern read (with or without a valid pose).",
              [](const CameraMetrics& c) { return c.stream.reads; });
    perCamera(w, m, "fima_valid_poses_total", T::Counter, "Frames with a pattern read and a valid pose.",
              [](const CameraMetrics& c) { return c.stream.valid_poses; });
    perCamera(w, m, "fima_no_reads_total", T::Counter, "Frames with no pattern read.",
              [](const CameraMetrics& c) { return c.stream.no_reads; });
    w.family("fima_read_failures_total", T::Counter,
             "Frames that failed, by the no-read page's reason: no_marker and no_pattern (no pattern read), "
             "pose_not_valid (read, its pose rejected).");
    for (const CameraMetrics& c : m.cameras) {
        for (std::size_t i = 0; i < kFailureReasons.size(); ++i) {
            MetricLabels labels = cameraLabels(c);
            labels.emplace_back("reason", kFailureReasons[i]);
            w.sample(labels, c.results.failures[i]);
        }
    }
    perCamera(w, m, "fima_frames_dropped_total", T::Counter,
              "Frames the pipeline dropped before detection (its queue full).",
              [](const CameraMetrics& c) { return c.stream.dropped; });
    perCamera(w, m, "fima_frames_skipped_total", T::Counter,
              "Frames the camera skipped (corrupt or short frames, never detected).",
              [](const CameraMetrics& c) { return c.skipped_frames; });
    perCamera(w, m, "fima_pipeline_frames", T::Gauge, "Frames in the pipeline now: waiting or being detected.",
              [](const CameraMetrics& c) { return static_cast<std::uint64_t>(c.stream.waiting + c.stream.in_flight); });
    w.family("fima_capture_to_result_seconds", T::Histogram,
             "Time from a frame's capture to its result's publication.");
    for (const CameraMetrics& c : m.cameras)
        w.histogram(cameraLabels(c), c.results.latency);
    w.family("fima_detection_seconds", T::Histogram, "Time the detector took on a frame.");
    for (const CameraMetrics& c : m.cameras)
        w.histogram(cameraLabels(c), c.results.detection);

    // Per camera: its health, as the Modbus status word and /api/status say it.
    perCamera(w, m, "fima_ready", T::Gauge, "1 while the camera reads frames (the Modbus ready bit).",
              [](const CameraMetrics& c) { return gauge(c.ready); });
    perCamera(
        w, m, "fima_fault", T::Gauge,
        "1 while a fault is raised for the camera: camera, store, calibration, light or image (the Modbus fault bit).",
        [](const CameraMetrics& c) { return gauge(c.fault); });
    perCamera(w, m, "fima_camera_fault", T::Gauge, "1 while the camera is lost (retried).",
              [](const CameraMetrics& c) { return gauge(c.camera_lost); });
    perCamera(w, m, "fima_image_degraded", T::Gauge, "1 while the image is too dark or too noisy for valid poses.",
              [](const CameraMetrics& c) { return gauge(c.image_degraded); });
    perCamera(w, m, "fima_light_fault", T::Gauge, "1 while the configured fill light is not driven.",
              [](const CameraMetrics& c) { return gauge(c.light_fault); });
    perCamera(w, m, "fima_calibration_mismatch", T::Gauge,
              "1 while the active calibration is of another image size (no pose).",
              [](const CameraMetrics& c) { return gauge(c.calibration_mismatch); });
    perCamera(w, m, "fima_light_on", T::Gauge, "1 while the fill light is switched on (the Modbus light switch).",
              [](const CameraMetrics& c) { return gauge(c.light_on); });
    w.family("fima_light_brightness_ratio", T::Gauge, "The fill light's brightness, 0 to 1 of full power.");
    for (const CameraMetrics& c : m.cameras)
        if (c.light_brightness) w.sample(cameraLabels(c), *c.light_brightness);
    perCamera(w, m, "fima_exposure_seconds", T::Gauge, "The camera's exposure time.",
              [](const CameraMetrics& c) { return c.exposure_us / 1e6; });

    // The reader's.
    w.family("fima_store_fault", T::Gauge, "1 while the store cannot be written (read-only, full, gone, failing).");
    w.sample({}, gauge(m.store_fault));
    w.family("fima_store_size_bytes", T::Gauge, "The store's file with its write-ahead log.");
    if (m.store_bytes) w.sample({}, *m.store_bytes);
    w.family("fima_modbus_clients", T::Gauge, "Modbus TCP connections open.");
    w.sample({}, m.modbus_clients);
    w.family("fima_stream_clients", T::Gauge, "Binary result stream sessions open.");
    w.sample({}, m.stream_clients);
    w.family("fima_stream_results_sent_total", T::Counter, "Results sent to stream subscribers.");
    w.sample({}, m.stream_results_sent);
    w.family("fima_stream_results_dropped_total", T::Counter,
             "Results a slow stream subscriber's queue dropped (its oldest first).");
    w.sample({}, m.stream_results_dropped);
    w.family("fima_web_connections", T::Gauge, "HTTP and WebSocket connections open on the web port.");
    w.sample({}, m.web_connections);
    w.family("fima_web_live_viewers", T::Gauge, "Live views (WebSockets) open.");
    w.sample({}, m.web_viewers);
    w.family("fima_web_requests_total", T::Counter, "HTTP requests answered on the web port (scrapes too).");
    w.sample({}, m.web_requests);
    w.family("fima_metrics_results_unseen_total", T::Counter,
             "Results the latency histograms and failure counts missed (their feed's queue was full).");
    w.sample({}, m.results_unseen);
    if (m.mqtt) {
        w.family("fima_mqtt_connected", T::Gauge, "1 while the MQTT publisher is connected to its broker.");
        w.sample({}, gauge(m.mqtt->connected));
        if (m.mqtt->messages_sent) {
            w.family("fima_mqtt_messages_sent_total", T::Counter, "MQTT messages published.");
            w.sample({}, *m.mqtt->messages_sent);
        }
        if (!m.mqtt->messages_dropped.empty()) {
            w.family("fima_mqtt_messages_dropped_total", T::Counter,
                     "MQTT messages not published, by reason (queue_full, disconnected, failed).");
            for (const auto& [reason, n] : m.mqtt->messages_dropped)
                w.sample(reason.empty() ? MetricLabels{} : MetricLabels{{"reason", reason}}, n);
        }
        if (m.mqtt->reconnects) {
            w.family("fima_mqtt_reconnects_total", T::Counter, "Reconnections of the MQTT publisher to its broker.");
            w.sample({}, *m.mqtt->reconnects);
        }
    }
    return w.finish();
}

} // namespace fima::web
