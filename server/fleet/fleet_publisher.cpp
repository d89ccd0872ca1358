#include "server/fleet/fleet_publisher.hpp"

#include <pthread.h>

#include <algorithm>
#include <fstream>
#include <iterator>

#include "server/fleet/fleet_json.hpp"
#include "server/net/reader_result_from_frame.hpp"

namespace fima::fleet {
namespace {

namespace setting = server::setting;

std::uint64_t nowMs() {
    return static_cast<std::uint64_t>(
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
            .count());
}

// A document's text with any invalid UTF-8 replaced (a payload is the detector's, but never throw).
std::string dump(const nlohmann::json& j) { return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace); }

Expected<std::string> readPassword(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return invalidArgument("mqtt.password_file cannot be read");
    std::string text;
    constexpr std::size_t kMax = 1024;
    text.resize(kMax + 1);
    in.read(text.data(), static_cast<std::streamsize>(text.size()));
    text.resize(static_cast<std::size_t>(in.gcount()));
    if (text.size() > kMax) return invalidArgument("mqtt.password_file holds more than 1 KiB");
    while (!text.empty() && (text.back() == '\n' || text.back() == '\r'))
        text.pop_back();
    if (text.find_first_of(std::string("\0\n", 2)) != std::string::npos)
        return invalidArgument("mqtt.password_file must hold the password on one line");
    return text;
}

} // namespace

Expected<std::optional<FleetOptions>> fleetOptionsFromSettings(const server::SettingMap& effective,
                                                               const std::optional<std::string>& broker,
                                                               const std::string& host_name) {
    const std::string url = broker.value_or(server::valueIn(effective, setting::kMqttBroker));
    if (url.empty()) return std::optional<FleetOptions>{};
    auto parsed = parseBrokerUrl(url);
    if (!parsed) return Error{parsed.error().code, (broker ? "--mqtt: " : "mqtt.broker: ") + parsed.error().message};
    FleetOptions o;
    o.mode = server::valueIn(effective, setting::kMqttMode) == "json" ? FleetMode::Json : FleetMode::Sparkplug;
    o.mqtt.broker = *parsed;
    o.group_id = server::valueIn(effective, setting::kMqttGroupId);
    if (auto s = checkSparkplugId(o.group_id, "mqtt.group_id"); !s) return s.error();
    const std::string node = server::valueIn(effective, setting::kMqttNodeId);
    o.node_id = node.empty() ? sanitizeSparkplugId(host_name) : node;
    if (auto s = checkSparkplugId(o.node_id, "mqtt.node_id"); !s) return s.error();
    const std::string client = server::valueIn(effective, setting::kMqttClientId);
    o.mqtt.client_id = client.empty() ? "fima-" + sanitizeSparkplugId(o.node_id) : client;
    // A client id of printable ASCII: a node id in another script gets a plain one.
    if (!checkClientId(o.mqtt.client_id))
        o.mqtt.client_id = "fima-reader-" + std::to_string(std::hash<std::string>{}(o.node_id) % 100000);
    if (o.mqtt.client_id.size() > kMaxClientId) o.mqtt.client_id.resize(kMaxClientId);
    o.mqtt.username = server::valueIn(effective, setting::kMqttUsername);
    const std::string password_file = server::valueIn(effective, setting::kMqttPasswordFile);
    if (!password_file.empty()) {
        auto password = readPassword(password_file);
        if (!password) return password.error();
        o.mqtt.password = std::move(*password);
    }
    o.mqtt.ca_file = server::valueIn(effective, setting::kMqttTlsCaFile);
    o.mqtt.keepalive_s = static_cast<int>(server::valueIn(effective, setting::kMqttKeepaliveS));
    o.max_rate_hz = server::valueIn(effective, setting::kMqttMaxRateHz);
    return std::optional<FleetOptions>(std::move(o));
}

Expected<std::unique_ptr<FleetPublisher>> FleetPublisher::create(FleetOptions options, server::ResultBus& bus,
                                                                 SnapshotFn snapshot, LogFn log) {
    if (auto s = checkSparkplugId(options.group_id, "the group id"); !s) return s.error();
    if (auto s = checkSparkplugId(options.node_id, "the node id"); !s) return s.error();
    for (const FleetCamera& c : options.cameras)
        if (auto s = checkSparkplugId(c.id, "a camera's device id"); !s) return s.error();
    std::unique_ptr<FleetPublisher> p(new FleetPublisher(std::move(options), bus, std::move(snapshot), std::move(log)));
    FleetPublisher* self = p.get();
    MqttHooks hooks;
    hooks.next_will = [self] {
        MqttWill w;
        const std::uint64_t bd = self->next_bd_seq_.load();
        self->next_bd_seq_ = (bd + 1) % 256;
        w.tag = bd;
        if (self->options_.mode == FleetMode::Sparkplug) {
            w.topic = nodeTopic(self->options_.group_id, MessageType::NDeath, self->options_.node_id);
            w.payload = encodeNodeDeath(bd, nowMs());
            w.qos = 1; // Sparkplug 3.0 §7.1: the NDEATH will at QoS 1, not retained
            w.retain = false;
        } else {
            w.topic = jsonNodeTopic(self->options_.node_id);
            w.payload = jsonOffline();
            w.qos = 1;
            w.retain = true;
        }
        return w;
    };
    hooks.connected = [self](std::uint64_t tag) {
        const std::lock_guard lock(self->mutex_);
        self->connected_tag_ = tag;
        self->woken_ = true;
        self->cv_.notify_one();
    };
    hooks.disconnected = [self](const std::string& text) {
        const std::lock_guard lock(self->mutex_);
        self->disconnected_ = true;
        self->disconnect_text_ = text;
        self->woken_ = true;
        self->cv_.notify_one();
    };
    auto connection = MqttConnection::create(p->options_.mqtt, std::move(hooks));
    if (!connection) return connection.error();
    p->connection_ = std::move(*connection);
    if (p->options_.mode == FleetMode::Sparkplug) {
        p->connection_->subscribe(nodeTopic(p->options_.group_id, MessageType::NCmd, p->options_.node_id),
                                  [self](std::string_view payload) {
                                      auto command = decodeNodeCommand(payload);
                                      if (!command) {
                                          self->commands_refused_ += 1;
                                          return;
                                      }
                                      if (*command != NodeCommand::Rebirth) return;
                                      self->rebirths_asked_ += 1;
                                      const std::lock_guard lock(self->mutex_);
                                      self->rebirth_ = true;
                                      self->woken_ = true;
                                      self->cv_.notify_one();
                                  });
    }
    return p;
}

FleetPublisher::FleetPublisher(FleetOptions options, server::ResultBus& bus, SnapshotFn snapshot, LogFn log)
    : options_(std::move(options)), bus_(bus), snapshot_fn_(std::move(snapshot)), log_(std::move(log)),
      limits_(rateLimits(options_.max_rate_hz, options_.counters_interval)) {
    latest_.resize(options_.cameras.size());
    sent_cameras_.resize(options_.cameras.size());
    camera_clocks_.resize(options_.cameras.size());
}

FleetPublisher::~FleetPublisher() { stop(); }

void FleetPublisher::subscribe(const std::string& topic, std::function<void(std::string_view)> callback) {
    connection_->subscribe(topic, std::move(callback));
}

void FleetPublisher::wake() {
    const std::lock_guard lock(mutex_);
    woken_ = true;
    cv_.notify_one();
}

void FleetPublisher::start() {
    if (thread_.joinable()) return;
    // A few results a camera: only the latest of each matters, at most max_rate_hz.
    feed_ = bus_.subscribe(
        4 * std::max<std::size_t>(1, options_.cameras.size()), [this] { wake(); }, server::Pixels::Drop);
    thread_ = std::thread([this] {
        pthread_setname_np(pthread_self(), "fima-mqtt");
        run();
    });
}

void FleetPublisher::stop() {
    if (!thread_.joinable()) return;
    {
        const std::lock_guard lock(mutex_);
        stop_requested_ = true;
        cv_.notify_one();
    }
    thread_.join();
    if (feed_) feed_->close();
}

void FleetPublisher::logConnection(bool connected, const std::string& text) {
    if (!log_) return;
    std::uint64_t held = 0;
    if (!log_throttle_.allow(FleetClock::now(), held)) return;
    log_(!connected, held > 0 ? text + " (" + std::to_string(held) + " connection changes not logged before)" : text);
}

std::vector<Metric> FleetPublisher::cameraTable(std::size_t k) const {
    const int number = options_.cameras[k].number;
    const auto it = std::find_if(snapshot_.cameras.begin(), snapshot_.cameras.end(),
                                 [number](const CameraSnapshot& c) { return c.number == number; });
    CameraSnapshot none;
    none.number = number;
    return cameraMetrics(number, it != snapshot_.cameras.end() ? *it : none, latest_[k]);
}

bool FleetPublisher::send(const std::string& topic, const std::string& payload, bool retain, bool sequenced) {
    const bool sent = connection_->publish(topic, payload, 0, retain) == PublishOutcome::Sent;
    if (sent && sequenced) (void)seq_.next();
    return sent;
}

void FleetPublisher::births(FleetClock::time_point now) {
    const std::uint64_t ms = nowMs();
    const std::string& group = options_.group_id;
    const std::string& node = options_.node_id;
    sent_node_ = nodeMetrics(options_.node, snapshot_);
    if (options_.mode == FleetMode::Sparkplug) {
        const std::uint64_t seq = seq_.birth();
        send(nodeTopic(group, MessageType::NBirth, node), encodeNodeBirth(bd_seq_, sent_node_, seq, ms), false, false);
    } else {
        std::vector<std::string> ids;
        for (const auto& c : options_.cameras)
            ids.push_back(c.id);
        send(jsonNodeTopic(node), dump(jsonNodeStatus(options_.node, snapshot_, ids)), true, false);
    }
    for (std::size_t k = 0; k < options_.cameras.size(); ++k) {
        sent_cameras_[k] = cameraTable(k);
        const std::string& device = options_.cameras[k].id;
        if (options_.mode == FleetMode::Sparkplug) {
            send(deviceTopic(group, MessageType::DBirth, node, device),
                 encodeDeviceBirth(sent_cameras_[k], seq_.peek(), ms), false, true);
        } else {
            const auto it =
                std::find_if(snapshot_.cameras.begin(), snapshot_.cameras.end(),
                             [&](const CameraSnapshot& c) { return c.number == options_.cameras[k].number; });
            if (it != snapshot_.cameras.end())
                send(jsonCameraTopic(node, device, "status"), dump(jsonCameraStatus(device, *it)), true, false);
        }
        camera_clocks_[k] = DataClock{now, now};
    }
    node_clock_ = DataClock{now, now};
    births_ += 1;
    born_ = true;
}

FleetClock::time_point FleetPublisher::publishData(FleetClock::time_point now) {
    const std::uint64_t ms = nowMs();
    const std::string& group = options_.group_id;
    const std::string& node = options_.node_id;
    const bool sparkplug = options_.mode == FleetMode::Sparkplug;
    FleetClock::time_point next = now + options_.counters_interval;

    // The node's own metrics (NDATA; JSON: the retained reader status).
    {
        const std::vector<Metric> current = nodeMetrics(options_.node, snapshot_);
        const bool changed = !changedMetrics(current, sent_node_, false).empty();
        const DataDecision d = decideData(node_clock_, changed, now, limits_);
        if (d.send) {
            if (d.counters) node_clock_.last_counters = now;
            const auto which = changedMetrics(current, sent_node_, d.counters);
            if (!which.empty()) {
                bool sent = false;
                if (sparkplug) {
                    sent = send(nodeTopic(group, MessageType::NData, node), encodeData(current, which, seq_.peek(), ms),
                                false, true);
                } else {
                    std::vector<std::string> ids;
                    for (const auto& c : options_.cameras)
                        ids.push_back(c.id);
                    sent = send(jsonNodeTopic(node), dump(jsonNodeStatus(options_.node, snapshot_, ids)), true, false);
                }
                node_clock_.last_data = now; // an attempt: the rate limit holds while disconnected too
                if (sent) {
                    for (const std::size_t k : which)
                        sent_node_[k] = current[k];
                    data_messages_ += 1;
                }
            }
        }
        next = std::min(next, decideData(node_clock_, false, now, limits_).next);
    }

    for (std::size_t k = 0; k < options_.cameras.size(); ++k) {
        const std::vector<Metric> current = cameraTable(k);
        std::vector<Metric>& sent_table = sent_cameras_[k];
        DataClock& clock = camera_clocks_[k];
        const bool changed = !changedMetrics(current, sent_table, false).empty();
        const DataDecision d = decideData(clock, changed, now, limits_);
        if (!d.send) {
            next = std::min(next, d.next);
            continue;
        }
        if (d.counters) clock.last_counters = now;
        const auto which = changedMetrics(current, sent_table, d.counters);
        if (which.empty()) {
            next = std::min(next, decideData(clock, false, now, limits_).next);
            continue;
        }
        const std::string& device = options_.cameras[k].id;
        bool sent = false;
        if (sparkplug) {
            sent = send(deviceTopic(group, MessageType::DData, node, device),
                        encodeData(current, which, seq_.peek(), ms), false, true);
        } else {
            const bool result = std::any_of(which.begin(), which.end(),
                                            [&](std::size_t i) { return current[i].group == MetricGroup::Result; });
            const bool status = std::any_of(which.begin(), which.end(),
                                            [&](std::size_t i) { return current[i].group != MetricGroup::Result; });
            sent = true;
            if (result)
                sent =
                    send(jsonCameraTopic(node, device, "result"), dump(jsonResult(device, latest_[k])), false, false);
            if (status) {
                const auto it =
                    std::find_if(snapshot_.cameras.begin(), snapshot_.cameras.end(),
                                 [&](const CameraSnapshot& c) { return c.number == options_.cameras[k].number; });
                if (it != snapshot_.cameras.end())
                    sent = send(jsonCameraTopic(node, device, "status"), dump(jsonCameraStatus(device, *it)), true,
                                false) &&
                           sent;
            }
        }
        clock.last_data = now; // an attempt: the rate limit holds while disconnected too
        if (sent) {
            for (const std::size_t i : which)
                sent_table[i] = current[i];
            data_messages_ += 1;
        }
        next = std::min(next, now + limits_.min_interval);
    }
    return next;
}

void FleetPublisher::deaths() {
    const std::uint64_t ms = nowMs();
    if (options_.mode == FleetMode::Sparkplug) {
        for (const FleetCamera& c : options_.cameras)
            send(deviceTopic(options_.group_id, MessageType::DDeath, options_.node_id, c.id),
                 encodeDeviceDeath(seq_.peek(), ms), false, true);
        send(nodeTopic(options_.group_id, MessageType::NDeath, options_.node_id), encodeNodeDeath(bd_seq_, ms), false,
             false);
    } else {
        send(jsonNodeTopic(options_.node_id), jsonOffline(), true, false);
    }
}

void FleetPublisher::run() {
    snapshot_ = snapshot_fn_ ? snapshot_fn_() : ReaderSnapshot{};
    if (auto s = connection_->start(); !s) {
        if (log_) log_(true, s.error().message);
    }
    auto next_status = FleetClock::now() + options_.status_interval;
    FleetClock::time_point wake_at = next_status;
    for (;;) {
        std::optional<std::uint64_t> connected;
        bool rebirth = false;
        bool disconnected = false;
        std::string disconnect_text;
        {
            std::unique_lock lock(mutex_);
            cv_.wait_until(lock, wake_at, [this] { return stop_requested_ || woken_; });
            if (stop_requested_) break;
            woken_ = false;
            connected.swap(connected_tag_);
            std::swap(rebirth, rebirth_);
            std::swap(disconnected, disconnected_);
            disconnect_text.swap(disconnect_text_);
        }
        const auto now = FleetClock::now();
        if (now >= next_status) {
            if (snapshot_fn_) snapshot_ = snapshot_fn_();
            next_status = now + options_.status_interval;
        }
        while (auto r = feed_->tryPop()) {
            for (std::size_t k = 0; k < options_.cameras.size(); ++k) {
                if (options_.cameras[k].number != r->camera_number) continue;
                latest_[k].result = server::readerResultFromFrame(*r);
                latest_[k].state = std::string(server::frameStateName(r->state));
            }
        }
        if (disconnected && !connected) {
            if (was_connected_ || !born_) logConnection(false, disconnect_text + "; reconnecting with back-off");
            was_connected_ = false;
        }
        if (connected) {
            bd_seq_ = *connected;
            logConnection(true, "connected to " + options_.mqtt.broker.endpoint() +
                                    (options_.mode == FleetMode::Sparkplug
                                         ? " (Sparkplug B, group " + options_.group_id + ", node " + options_.node_id +
                                               ", bdSeq " + std::to_string(bd_seq_) + ")"
                                         : " (JSON, fima/" + options_.node_id + "/...)"));
            was_connected_ = true;
            births(now);
        } else if (rebirth && connection_->state() == MqttState::Connected) {
            births(now);
        }
        wake_at = next_status;
        // Born once: DATA goes on being attempted while the broker is away, each one dropped and
        // counted by the connection (nothing is buffered); the next connect's births send it all.
        if (born_) wake_at = std::min(wake_at, publishData(now));
    }
    if (born_ && connection_->state() == MqttState::Connected) deaths();
    connection_->stop(options_.stop_drain);
}

nlohmann::json FleetPublisher::status() const {
    const MqttStats s = connection_->stats();
    const char* state = s.state == MqttState::Stopped ? "off" : mqttStateName(s.state);
    return {{"state", state},
            {"mode", options_.mode == FleetMode::Sparkplug ? "sparkplug" : "json"},
            {"broker", options_.mqtt.broker.endpoint()},
            {"tls", options_.mqtt.broker.tls},
            {"group_id", options_.group_id},
            {"node_id", options_.node_id},
            {"messages_sent", s.sent},
            {"data_messages", data_messages_.load()},
            {"dropped",
             {{"queue_full", s.dropped_queue_full}, {"disconnected", s.dropped_disconnected}, {"failed", s.failed}}},
            {"in_flight", s.in_flight},
            {"reconnects", s.connects > 0 ? s.connects - 1 : 0},
            {"births", births_.load()},
            {"rebirths_asked", rebirths_asked_.load()},
            {"commands_refused", commands_refused_.load()},
            {"inbound_dropped", s.inbound_dropped},
            {"last_error", s.last_error.empty() ? nlohmann::json() : nlohmann::json(s.last_error)}};
}

} // namespace fima::fleet
