// One connection to the plant's MQTT broker (libmosquitto, MQTT 3.1.1), for the fleet publisher
// and the fleet registry: publish without ever blocking the caller, subscribe with a callback, and
// stay connected on its own.
//
// Threads: libmosquitto's network thread (mosquitto_loop_start) owns the socket: it connects,
// reads, writes, keeps the connection alive (keepalive), and reconnects with an exponential
// back-off (reconnect_min * n², capped at reconnect_max); every callback below runs on it.
// start() is called by the owner's thread (it may resolve the broker's name: not the io thread);
// publish(), subscribe() and stats() from any thread; stop() once, by the owner.
// Before each reconnect (on the network thread, in the disconnect callback) the next last will is
// asked of Hooks::next_will, so that each CONNECT carries its own (Sparkplug's NDEATH with the
// bdSeq of that connection); Hooks::connected receives the will's tag of the connection made.
// Subscriptions are made again after every connect.
//
// The outbound queue is bounded: messages handed to libmosquitto and not yet written to the socket
// (its on_publish) are counted; beyond max_in_flight a publish is refused (counted as dropped), and
// while not connected every publish is dropped (counted), never buffered. Inbound messages larger
// than max_inbound_bytes are dropped unread (counted, the last error says so).
// Thread-safety: thread-safe (atomics and one mutex for the subscriptions and the last error); the
// hooks and subscription callbacks run on the network thread, one at a time: they must be quick
// (hand work to another thread) and must not call stop().
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/expected.hpp"
#include "server/fleet/mqtt_names.hpp"

struct mosquitto;
struct mosquitto_message;

namespace fima::fleet {

struct MqttOptions {
    BrokerUrl broker;
    std::string client_id;
    std::string username; // empty: none
    std::string password; // read from mqtt.password_file by the caller; never logged
    std::string ca_file;  // mqtts: the CA bundle to verify the broker with; empty: the system's
    int keepalive_s = 30;
    std::size_t max_in_flight = 256;
    std::size_t max_inbound_bytes = 1 << 20;
    std::chrono::seconds reconnect_min{1};
    std::chrono::seconds reconnect_max{30};
};

struct MqttWill {
    std::string topic;
    std::string payload;
    int qos = 1;
    bool retain = false;
    std::uint64_t tag = 0; // the owner's (Sparkplug: the bdSeq)
};

struct MqttHooks {
    std::function<MqttWill()> next_will;                      // before the first connect and each reconnect
    std::function<void(std::uint64_t will_tag)> connected;    // CONNACK accepted
    std::function<void(const std::string& why)> disconnected; // lost, refused or failed to connect
};

enum class MqttState { Connecting, Connected, Disconnected, Stopped };
[[nodiscard]] const char* mqttStateName(MqttState s); // "connecting", "connected", ...

enum class PublishOutcome { Sent, QueueFull, Disconnected, Failed };

struct MqttStats {
    MqttState state = MqttState::Connecting;
    std::uint64_t sent = 0;                 // handed to libmosquitto
    std::uint64_t written = 0;              // written to the socket (on_publish)
    std::uint64_t dropped_queue_full = 0;   // refused: max_in_flight messages not yet written
    std::uint64_t dropped_disconnected = 0; // refused: not connected
    std::uint64_t failed = 0;               // libmosquitto refused them (too large, ...)
    std::uint64_t connects = 0;             // CONNACKs accepted
    std::uint64_t inbound = 0;              // messages given to a subscription
    std::uint64_t inbound_dropped = 0;      // larger than max_inbound_bytes
    std::size_t in_flight = 0;
    std::string last_error; // in words, no credentials or paths
};

class MqttConnection {
  public:
    // The client made and configured (TLS, credentials, keepalive, back-off); nothing connects yet.
    // Errors: an option libmosquitto refuses (a CA file it cannot load is found at connect time and
    // reported in last_error).
    [[nodiscard]] static Expected<std::unique_ptr<MqttConnection>> create(MqttOptions options, MqttHooks hooks);
    ~MqttConnection();
    MqttConnection(const MqttConnection&) = delete;
    MqttConnection& operator=(const MqttConnection&) = delete;
    MqttConnection(MqttConnection&&) = delete;
    MqttConnection& operator=(MqttConnection&&) = delete;

    // The first will, connect_async and the network thread. A broker that cannot be reached is no
    // error: the network thread keeps trying. Errors: the thread cannot start.
    [[nodiscard]] Status start();
    // Queues one message; never blocks.
    PublishOutcome publish(const std::string& topic, std::string_view payload, int qos, bool retain);
    // `callback(payload)` for every message on `topic` (a filter: + and # allowed), from the next
    // connect on, and at once when connected. QoS 1 (retained documents arrive on subscribe).
    void subscribe(const std::string& topic, std::function<void(std::string_view payload)> callback);
    // Waits up to `drain` for the messages in flight to be written, disconnects (the broker sends
    // no will), and joins the network thread: within about drain + 0.5 s, whatever the broker does.
    void stop(std::chrono::milliseconds drain);
    [[nodiscard]] MqttStats stats() const;
    [[nodiscard]] MqttState state() const { return state_.load(); }

  private:
    MqttConnection(MqttOptions options, MqttHooks hooks, struct mosquitto* mosq);
    static void onConnect(struct mosquitto* m, void* self, int rc);
    static void onDisconnect(struct mosquitto* m, void* self, int rc);
    static void onPublish(struct mosquitto* m, void* self, int mid);
    static void onMessage(struct mosquitto* m, void* self, const struct mosquitto_message* msg);
    void setWill();
    void setError(std::string text);

    struct Subscription {
        std::string topic;
        std::function<void(std::string_view)> callback;
    };

    MqttOptions options_;
    MqttHooks hooks_;
    struct mosquitto* mosq_;
    std::atomic<MqttState> state_{MqttState::Connecting};
    std::atomic<std::uint64_t> will_tag_{0}; // of the will the next CONNECT carries (network thread)
    std::atomic<std::uint64_t> sent_{0}, written_{0}, dropped_full_{0}, dropped_disconnected_{0}, failed_{0};
    std::atomic<std::uint64_t> connects_{0}, inbound_{0}, inbound_dropped_{0};
    std::atomic<std::size_t> in_flight_{0};
    mutable std::mutex mutex_; // guards subscriptions_, last_error_
    std::vector<Subscription> subscriptions_;
    std::string last_error_;
    bool started_ = false;
    std::atomic<bool> stopped_{false}; // stop() began: our own DISCONNECT follows
};

} // namespace fima::fleet
