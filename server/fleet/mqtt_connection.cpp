#include "server/fleet/mqtt_connection.hpp"

#include <mosquitto.h>
#include <pthread.h>

#include <thread>

namespace fima::fleet {
namespace {

// The network thread may be cancelled by stop() (loop_stop with force, when the broker is away and
// the thread sleeps in its back-off): never inside one of our callbacks, which hold our mutex or
// libmosquitto's callback mutex.
class NoCancel {
  public:
    NoCancel() { pthread_setcancelstate(PTHREAD_CANCEL_DISABLE, &old_); }
    ~NoCancel() { pthread_setcancelstate(old_, nullptr); }
    NoCancel(const NoCancel&) = delete;
    NoCancel& operator=(const NoCancel&) = delete;
    NoCancel(NoCancel&&) = delete;
    NoCancel& operator=(NoCancel&&) = delete;

  private:
    int old_ = PTHREAD_CANCEL_ENABLE;
};

std::string shown(std::string_view s) {
    std::string out;
    for (const char c : s.substr(0, 64))
        out += (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) ? '?' : c;
    return s.size() > 64 ? out + "..." : out;
}

// In words, for last_error: libmosquitto's text (errno's for MOSQ_ERR_ERRNO).
std::string why(int rc) { return mosquitto_strerror(rc); }

void decrementSaturating(std::atomic<std::size_t>& n) {
    std::size_t v = n.load();
    while (v > 0 && !n.compare_exchange_weak(v, v - 1)) {}
}

} // namespace

const char* mqttStateName(MqttState s) {
    switch (s) {
    case MqttState::Connecting:
        return "connecting";
    case MqttState::Connected:
        return "connected";
    case MqttState::Disconnected:
        return "disconnected";
    case MqttState::Stopped:
        return "stopped";
    }
    return "?";
}

Expected<std::unique_ptr<MqttConnection>> MqttConnection::create(MqttOptions options, MqttHooks hooks) {
    static std::once_flag init;
    std::call_once(init, [] { mosquitto_lib_init(); }); // process-wide, never cleaned up
    if (auto s = checkClientId(options.client_id); !s) return s.error();
    if (options.keepalive_s < 5 || options.keepalive_s > 65535)
        return invalidArgument("MQTT keepalive must be 5-65535 s");
    struct mosquitto* mosq = mosquitto_new(options.client_id.c_str(), true, nullptr);
    if (mosq == nullptr) return Error{Error::Code::Internal, "MQTT: cannot make a client (out of memory)"};
    std::unique_ptr<MqttConnection> c(new MqttConnection(std::move(options), std::move(hooks), mosq));
    const MqttOptions& o = c->options_;
    mosquitto_user_data_set(mosq, c.get());
    mosquitto_int_option(mosq, MOSQ_OPT_PROTOCOL_VERSION, MQTT_PROTOCOL_V311); // Sparkplug B 3.0's
    if (!o.username.empty()) {
        if (const int rc =
                mosquitto_username_pw_set(mosq, o.username.c_str(), o.password.empty() ? nullptr : o.password.c_str());
            rc != MOSQ_ERR_SUCCESS)
            return invalidArgument("MQTT user name refused: " + why(rc));
    }
    if (o.broker.tls) {
        int rc = MOSQ_ERR_SUCCESS;
        if (o.ca_file.empty()) {
            rc = mosquitto_int_option(mosq, MOSQ_OPT_TLS_USE_OS_CERTS, 1);
        } else {
            rc = mosquitto_tls_set(mosq, o.ca_file.c_str(), nullptr, nullptr, nullptr, nullptr);
        }
        if (rc != MOSQ_ERR_SUCCESS)
            return invalidArgument(o.ca_file.empty() ? "MQTT TLS: the system's CA certificates cannot be used"
                                                     : "mqtt.tls_ca_file cannot be read");
        // The broker's certificate must name the host of the URL (libmosquitto's default, said here).
        mosquitto_tls_insecure_set(mosq, false);
    }
    mosquitto_reconnect_delay_set(mosq, static_cast<unsigned>(o.reconnect_min.count()),
                                  static_cast<unsigned>(o.reconnect_max.count()), true);
    mosquitto_connect_callback_set(mosq, &MqttConnection::onConnect);
    mosquitto_disconnect_callback_set(mosq, &MqttConnection::onDisconnect);
    mosquitto_publish_callback_set(mosq, &MqttConnection::onPublish);
    mosquitto_message_callback_set(mosq, &MqttConnection::onMessage);
    return c;
}

MqttConnection::MqttConnection(MqttOptions options, MqttHooks hooks, struct mosquitto* mosq)
    : options_(std::move(options)), hooks_(std::move(hooks)), mosq_(mosq) {}

MqttConnection::~MqttConnection() {
    stop(std::chrono::milliseconds(0));
    mosquitto_destroy(mosq_);
}

void MqttConnection::setWill() {
    if (!hooks_.next_will) return;
    const MqttWill w = hooks_.next_will();
    if (const int rc = mosquitto_will_set(mosq_, w.topic.c_str(), static_cast<int>(w.payload.size()), w.payload.data(),
                                          w.qos, w.retain);
        rc != MOSQ_ERR_SUCCESS) {
        setError("the last will was refused: " + why(rc));
        return;
    }
    will_tag_ = w.tag;
}

void MqttConnection::setError(std::string text) {
    const std::lock_guard lock(mutex_);
    last_error_ = std::move(text);
}

Status MqttConnection::start() {
    if (started_) return Done{};
    started_ = true;
    setWill();
    // Resolves the host (blocking: the caller's thread) and begins a non-blocking connect; a
    // refusal or an unknown host is retried by the network thread.
    const int rc =
        mosquitto_connect_async(mosq_, options_.broker.host.c_str(), options_.broker.port, options_.keepalive_s);
    if (rc == MOSQ_ERR_INVAL) return invalidArgument("MQTT: the broker address was refused");
    if (rc != MOSQ_ERR_SUCCESS) {
        state_ = MqttState::Disconnected;
        setError("cannot connect to " + options_.broker.endpoint() + ": " + why(rc));
    }
    if (const int lrc = mosquitto_loop_start(mosq_); lrc != MOSQ_ERR_SUCCESS)
        return Error{Error::Code::Internal, "MQTT: cannot start the network thread: " + why(lrc)};
    return Done{};
}

PublishOutcome MqttConnection::publish(const std::string& topic, std::string_view payload, int qos, bool retain) {
    if (state_ != MqttState::Connected) {
        dropped_disconnected_ += 1;
        return PublishOutcome::Disconnected;
    }
    if (in_flight_.fetch_add(1) >= options_.max_in_flight) {
        decrementSaturating(in_flight_);
        dropped_full_ += 1;
        return PublishOutcome::QueueFull;
    }
    int mid = 0;
    const int rc =
        mosquitto_publish(mosq_, &mid, topic.c_str(), static_cast<int>(payload.size()), payload.data(), qos, retain);
    if (rc == MOSQ_ERR_SUCCESS) {
        sent_ += 1;
        return PublishOutcome::Sent;
    }
    decrementSaturating(in_flight_);
    if (rc == MOSQ_ERR_NO_CONN) {
        dropped_disconnected_ += 1;
        return PublishOutcome::Disconnected;
    }
    failed_ += 1;
    setError("a message to " + shown(topic) + " was refused: " + why(rc));
    return PublishOutcome::Failed;
}

void MqttConnection::subscribe(const std::string& topic, std::function<void(std::string_view)> callback) {
    {
        const std::lock_guard lock(mutex_);
        subscriptions_.push_back({topic, std::move(callback)});
    }
    if (state_ == MqttState::Connected) mosquitto_subscribe(mosq_, nullptr, topic.c_str(), 1);
}

void MqttConnection::stop(std::chrono::milliseconds drain) {
    if (stopped_) return;
    stopped_ = true;
    if (!started_) {
        state_ = MqttState::Stopped;
        return;
    }
    const auto until = std::chrono::steady_clock::now() + drain;
    while (state_ == MqttState::Connected && in_flight_ > 0 && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    const bool was_connected = state_ == MqttState::Connected;
    mosquitto_disconnect(mosq_); // DISCONNECT: the broker discards the will
    bool clean = false;
    if (was_connected) {
        const auto bound = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
        while (!(clean = state_ != MqttState::Connected) && std::chrono::steady_clock::now() < bound)
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    // Not connected: the network thread may sleep in its back-off for up to reconnect_max, or wait
    // for a connect: cancelled (never inside a callback, NoCancel).
    mosquitto_loop_stop(mosq_, !clean);
    state_ = MqttState::Stopped;
}

MqttStats MqttConnection::stats() const {
    MqttStats s;
    s.state = state_;
    s.sent = sent_;
    s.written = written_;
    s.dropped_queue_full = dropped_full_;
    s.dropped_disconnected = dropped_disconnected_;
    s.failed = failed_;
    s.connects = connects_;
    s.inbound = inbound_;
    s.inbound_dropped = inbound_dropped_;
    s.in_flight = in_flight_;
    const std::lock_guard lock(mutex_);
    s.last_error = last_error_;
    return s;
}

void MqttConnection::onConnect(struct mosquitto* /*m*/, void* self, int rc) {
    const NoCancel no_cancel;
    auto* c = static_cast<MqttConnection*>(self);
    if (rc != 0) {
        c->setError("the broker refused the connection: " + std::string(mosquitto_connack_string(rc)));
        return; // libmosquitto closes it: onDisconnect follows
    }
    c->in_flight_ = 0; // a new session: what the last one had queued is gone
    c->connects_ += 1;
    c->state_ = MqttState::Connected;
    std::vector<std::string> topics;
    {
        const std::lock_guard lock(c->mutex_);
        for (const auto& s : c->subscriptions_)
            topics.push_back(s.topic);
    }
    for (const auto& t : topics)
        mosquitto_subscribe(c->mosq_, nullptr, t.c_str(), 1);
    if (c->hooks_.connected) c->hooks_.connected(c->will_tag_);
}

void MqttConnection::onDisconnect(struct mosquitto* /*m*/, void* self, int rc) {
    const NoCancel no_cancel;
    auto* c = static_cast<MqttConnection*>(self);
    const bool was = c->state_ == MqttState::Connected;
    c->state_ = MqttState::Disconnected;
    if (c->stopped_) return; // our own DISCONNECT
    const std::string text = rc == 0 ? "disconnected"
                             : was   ? "connection to " + c->options_.broker.endpoint() + " lost: " + why(rc)
                                     : "cannot connect to " + c->options_.broker.endpoint() + ": " + why(rc);
    c->setError(text);
    c->setWill(); // the next CONNECT's (a new bdSeq)
    if (c->hooks_.disconnected) c->hooks_.disconnected(text);
}

void MqttConnection::onPublish(struct mosquitto* /*m*/, void* self, int /*mid*/) {
    const NoCancel no_cancel;
    auto* c = static_cast<MqttConnection*>(self);
    c->written_ += 1;
    decrementSaturating(c->in_flight_);
}

void MqttConnection::onMessage(struct mosquitto* /*m*/, void* self, const struct mosquitto_message* msg) {
    const NoCancel no_cancel;
    auto* c = static_cast<MqttConnection*>(self);
    if (msg == nullptr || msg->topic == nullptr || msg->payloadlen < 0) return;
    const auto size = static_cast<std::size_t>(msg->payloadlen);
    if (size > c->options_.max_inbound_bytes) {
        c->inbound_dropped_ += 1;
        c->setError("a message of " + std::to_string(size) + " bytes on " + shown(msg->topic) + " dropped: more than " +
                    std::to_string(c->options_.max_inbound_bytes) + " bytes");
        return;
    }
    std::vector<std::function<void(std::string_view)>> targets;
    {
        const std::lock_guard lock(c->mutex_);
        for (const auto& s : c->subscriptions_) {
            bool match = false;
            if (mosquitto_topic_matches_sub(s.topic.c_str(), msg->topic, &match) == MOSQ_ERR_SUCCESS && match)
                targets.push_back(s.callback);
        }
    }
    if (targets.empty()) return;
    c->inbound_ += 1;
    const std::string_view payload(static_cast<const char*>(msg->payload), size);
    for (const auto& t : targets)
        t(payload);
}

} // namespace fima::fleet
