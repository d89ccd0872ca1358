// The reader's results and health to the plant's MQTT broker (docs/fleet.md "MQTT"): Eclipse
// Sparkplug B 3.0 (the reader an edge node, each camera a device) or plain JSON (fleet_json.hpp).
//
// Threads: its own thread (`fima-mqtt`) does all the work: it connects (MqttConnection, whose
// network thread owns the socket), takes the results from the ResultBus with its own small
// subscription (Pixels::Drop, a few results a camera: when it falls behind it loses its own oldest
// results, never slows the pipeline), calls the status snapshot (the owner's function, which must
// be thread-safe) every status interval, and publishes: on each connect an NBIRTH and a DBIRTH
// per camera; DDATA on change, at most max_rate_hz a camera, the counters at least every counters
// interval; on NCMD "Node Control/Rebirth" the births again; on stop() a DDEATH per camera, the
// NDEATH, and a clean disconnect. Publishing never blocks: a full queue or a broker away drops
// (counted in status()), and births are made again at the next connect. The connection's network
// thread only sets flags for this thread (connected, disconnected, rebirth asked).
// Ownership: the owner keeps the ResultBus and whatever the snapshot and log functions use alive
// until stop() returned.
// Thread-safety: start(), stop() from the owner's thread; status() and subscribe() from any thread.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "server/fleet/mqtt_connection.hpp"
#include "server/fleet/publish_rate.hpp"
#include "server/fleet/reader_snapshot.hpp"
#include "server/fleet/sparkplug.hpp"
#include "server/pipeline/result_bus.hpp"
#include "server/store/settings.hpp"

namespace fima::fleet {

enum class FleetMode { Sparkplug, Json };

struct FleetCamera {
    int number = 1;
    std::string id; // its Sparkplug device id (sanitizeSparkplugId of its name)
};

struct FleetOptions {
    FleetMode mode = FleetMode::Sparkplug;
    MqttOptions mqtt;
    std::string group_id = "FiMa";
    std::string node_id; // checked (checkSparkplugId) or sanitized
    double max_rate_hz = 10;
    std::chrono::milliseconds status_interval{1000};   // the snapshot, and the faults' latency
    std::chrono::milliseconds counters_interval{5000}; // counters, rates, uptime
    std::chrono::milliseconds stop_drain{1000};        // at stop, for the deaths to be written
    NodeInfo node;
    std::vector<FleetCamera> cameras;
};

// The options from the effective settings (docs/fleet.md "Settings"), `broker` in place of
// mqtt.broker when given (fima serve --mqtt), `host_name` the node id when mqtt.node_id is empty.
// The password is read from mqtt.password_file (at most 1 KiB, its last line end dropped). Errors
// name the setting, never a path or the password. None: mqtt.broker is empty (MQTT is off).
[[nodiscard]] Expected<std::optional<FleetOptions>> fleetOptionsFromSettings(const server::SettingMap& effective,
                                                                             const std::optional<std::string>& broker,
                                                                             const std::string& host_name);

class FleetPublisher {
  public:
    using SnapshotFn = std::function<ReaderSnapshot()>;
    using LogFn = std::function<void(bool warning, const std::string& text)>;

    [[nodiscard]] static Expected<std::unique_ptr<FleetPublisher>> create(FleetOptions options, server::ResultBus& bus,
                                                                          SnapshotFn snapshot, LogFn log);
    ~FleetPublisher();
    FleetPublisher(const FleetPublisher&) = delete;
    FleetPublisher& operator=(const FleetPublisher&) = delete;
    FleetPublisher(FleetPublisher&&) = delete;
    FleetPublisher& operator=(FleetPublisher&&) = delete;

    void start(); // its thread: returns at once (the connection is made there)
    // The deaths, the disconnect, the thread joined: within about stop_drain + 1 s.
    void stop();
    // For /api/status "mqtt": state (connecting, connected, disconnected), mode, broker (host:port),
    // group and node ids, messages sent, dropped (queue_full, disconnected), reconnects, births,
    // last_error in words.
    [[nodiscard]] nlohmann::json status() const;
    // The connection's subscribe (mqtt_connection.hpp): `callback(payload)` on its network thread,
    // payloads of at most 1 MiB, for every message on `topic`, made again after each reconnect.
    void subscribe(const std::string& topic, std::function<void(std::string_view payload)> callback);

  private:
    FleetPublisher(FleetOptions options, server::ResultBus& bus, SnapshotFn snapshot, LogFn log);
    void run();
    void births(FleetClock::time_point now);
    FleetClock::time_point publishData(FleetClock::time_point now); // the next time to look
    void deaths();
    bool send(const std::string& topic, const std::string& payload, bool retain, bool sequenced);
    void wake();
    void logConnection(bool connected, const std::string& text);
    [[nodiscard]] std::vector<Metric> cameraTable(std::size_t k) const;

    FleetOptions options_;
    server::ResultBus& bus_;
    SnapshotFn snapshot_fn_;
    LogFn log_;
    RateLimits limits_;
    std::unique_ptr<MqttConnection> connection_;
    std::shared_ptr<server::Subscription> feed_;
    std::thread thread_;

    // Set by the connection's network thread and the bus (wake()), taken by this thread.
    std::mutex mutex_;
    std::condition_variable cv_;
    bool stop_requested_ = false;
    bool woken_ = false;
    std::optional<std::uint64_t> connected_tag_; // a connect to answer with births (its will's bdSeq)
    bool rebirth_ = false;
    bool disconnected_ = false;
    std::string disconnect_text_;

    // This thread's own.
    ReaderSnapshot snapshot_;
    std::vector<CameraResult> latest_; // camera k's at [k]
    std::vector<Metric> sent_node_;
    std::vector<std::vector<Metric>> sent_cameras_;
    DataClock node_clock_;
    std::vector<DataClock> camera_clocks_;
    SeqCounter seq_;
    std::uint64_t bd_seq_ = 0;                  // of the session the births were made for
    std::atomic<std::uint64_t> next_bd_seq_{0}; // the next will's (start(), then the network thread)
    bool born_ = false;                         // births made once (DATA from then on, connected or not)
    bool was_connected_ = false;
    LogThrottle log_throttle_;

    std::atomic<std::uint64_t> births_{0}, rebirths_asked_{0}, commands_refused_{0};
    std::atomic<std::uint64_t> data_messages_{0};
};

} // namespace fima::fleet
