// The MQTT connection and the fleet publisher (server/fleet/mqtt_connection.hpp,
// fleet_publisher.hpp) against Debian's mosquitto, started here on a free loopback port with a
// temporary configuration (no persistence): births, data, deaths at stop, the bounded stop with
// no broker, the inbound size cap, the outbound bound and the drops while disconnected.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "server/fleet/fleet_publisher.hpp"
#include "server/fleet/mqtt_connection.hpp"
#include "sparkplug_b.pb.h"

using namespace fima::fleet;
using namespace std::chrono_literals;
namespace pb = org::eclipse::tahu::protobuf;

extern char** environ; // NOLINT(readability-redundant-declaration): posix_spawn's environment

namespace {

int freePort() {
    const int s = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t n = sizeof a;
    (void)::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
    (void)::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n);
    ::close(s);
    return ntohs(a.sin_port);
}

bool listening(int port) {
    const int s = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    const bool ok = ::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    ::close(s);
    return ok;
}

// mosquitto on 127.0.0.1:port while it lives.
class Broker {
  public:
    Broker() : port_(freePort()) {
        dir_ = std::filesystem::temp_directory_path() /
               ("fima-mqtt-unit-" + std::to_string(::getpid()) + "-" + std::to_string(port_));
        std::filesystem::create_directories(dir_);
        const auto conf = dir_ / "mosquitto.conf";
        std::ofstream(conf) << "listener " << port_
                            << " 127.0.0.1\nallow_anonymous true\npersistence false\nlog_dest none\n";
        std::string program = std::filesystem::exists("/usr/sbin/mosquitto") ? "/usr/sbin/mosquitto" : "mosquitto";
        std::string c = conf.string();
        std::string flag = "-c";
        char* argv[] = {program.data(), flag.data(), c.data(), nullptr};
        if (posix_spawnp(&pid_, program.c_str(), nullptr, nullptr, argv, environ) != 0) pid_ = -1;
        for (int k = 0; k < 200 && pid_ > 0 && !listening(port_); ++k)
            std::this_thread::sleep_for(20ms);
    }
    ~Broker() {
        if (pid_ > 0) {
            ::kill(pid_, SIGTERM);
            ::waitpid(pid_, nullptr, 0);
        }
        std::error_code ec;
        std::filesystem::remove_all(dir_, ec);
    }
    Broker(const Broker&) = delete;
    Broker& operator=(const Broker&) = delete;
    Broker(Broker&&) = delete;
    Broker& operator=(Broker&&) = delete;
    [[nodiscard]] bool up() const { return pid_ > 0 && listening(port_); }
    [[nodiscard]] int port() const { return port_; }

  private:
    int port_;
    pid_t pid_ = -1;
    std::filesystem::path dir_;
};

MqttOptions optionsFor(int port, const std::string& client) {
    MqttOptions o;
    o.broker.host = "127.0.0.1";
    o.broker.port = port;
    o.client_id = client;
    o.keepalive_s = 10;
    return o;
}

// A client collecting every message on a filter.
class Collector {
  public:
    Collector(int port, const std::string& filter) {
        static std::atomic<int> made{0};
        auto c = MqttConnection::create(optionsFor(port, "collector-" + std::to_string(made++)), {});
        EXPECT_TRUE(c);
        connection_ = std::move(*c);
        connection_->subscribe(filter, [this](std::string_view payload) {
            const std::lock_guard lock(mutex_);
            payloads_.emplace_back(payload);
        });
        EXPECT_TRUE(connection_->start());
        for (int k = 0; k < 250 && connection_->state() != MqttState::Connected; ++k)
            std::this_thread::sleep_for(20ms);
        std::this_thread::sleep_for(100ms); // its SUBSCRIBE acknowledged
    }
    [[nodiscard]] std::vector<std::string> payloads() const {
        const std::lock_guard lock(mutex_);
        return payloads_;
    }
    bool waitFor(std::size_t n, std::chrono::milliseconds timeout = 5000ms) const {
        const auto until = std::chrono::steady_clock::now() + timeout;
        while (payloads().size() < n && std::chrono::steady_clock::now() < until)
            std::this_thread::sleep_for(10ms);
        return payloads().size() >= n;
    }
    MqttConnection& connection() { return *connection_; }

  private:
    std::unique_ptr<MqttConnection> connection_;
    mutable std::mutex mutex_;
    std::vector<std::string> payloads_;
};

pb::Payload decode(const std::string& s) {
    pb::Payload p;
    EXPECT_TRUE(p.ParseFromString(s));
    return p;
}

} // namespace

TEST(SparkplugPublisher, BirthsDataAndDeathsOnABroker) {
    Broker broker;
    if (!broker.up()) GTEST_SKIP() << "mosquitto is not installed (packaging/install-deps.sh)";
    Collector nbirth(broker.port(), "spBv1.0/G/NBIRTH/unit");
    Collector dbirth(broker.port(), "spBv1.0/G/DBIRTH/unit/cam1");
    Collector ddata(broker.port(), "spBv1.0/G/DDATA/unit/cam1");
    Collector deaths(broker.port(), "spBv1.0/G/+/unit/#");
    Collector ndeath(broker.port(), "spBv1.0/G/NDEATH/unit");

    fima::server::ResultBus bus;
    std::atomic<std::uint32_t> reads{10};
    FleetOptions o;
    o.mqtt = optionsFor(broker.port(), "fima-unit");
    o.group_id = "G";
    o.node_id = "unit";
    o.status_interval = 50ms;
    o.counters_interval = 200ms;
    o.node = NodeInfo{"test", 1};
    o.cameras = {{1, "cam1"}};
    auto publisher = FleetPublisher::create(o, bus,
                                            [&] {
                                                ReaderSnapshot s;
                                                CameraSnapshot& c = s.cameras.emplace_back();
                                                c.number = 1;
                                                c.name = "cam1";
                                                c.counters.reads = reads;
                                                return s;
                                            },
                                            {});
    ASSERT_TRUE(publisher) << publisher.error().message;
    (*publisher)->start();
    ASSERT_TRUE(nbirth.waitFor(1));
    ASSERT_TRUE(dbirth.waitFor(1));
    const pb::Payload nb = decode(nbirth.payloads()[0]);
    EXPECT_EQ(nb.seq(), 0U);
    EXPECT_EQ(nb.metrics(0).name(), "bdSeq");
    EXPECT_EQ(nb.metrics(0).long_value(), 0U);
    EXPECT_EQ(decode(dbirth.payloads()[0]).seq(), 1U);

    auto r = std::make_shared<fima::server::FrameResult>();
    r->stream = "cam1";
    r->camera_number = 1;
    r->sequence = 7;
    r->state = fima::server::FrameState::Read; // a change of Read/State
    bus.onResult(r);
    reads = 20; // a change of the counters
    ASSERT_TRUE(ddata.waitFor(2));
    std::set<std::uint64_t> aliases;
    for (const auto& p : ddata.payloads()) {
        const pb::Payload d = decode(p);
        for (const auto& m : d.metrics())
            aliases.insert(m.alias());
    }
    EXPECT_EQ(aliases.count(1001), 1U); // Read/State
    const auto status = (*publisher)->status();
    EXPECT_EQ(status["state"], "connected");
    EXPECT_EQ(status["births"], 1);

    const auto t0 = std::chrono::steady_clock::now();
    (*publisher)->stop();
    EXPECT_LT(std::chrono::steady_clock::now() - t0, 2500ms);
    ASSERT_TRUE(ndeath.waitFor(1));
    const pb::Payload nd = decode(ndeath.payloads()[0]);
    EXPECT_FALSE(nd.has_seq());
    EXPECT_EQ(nd.metrics(0).long_value(), 0U);
    bool ddeath = false;
    for (const auto& p : deaths.payloads())
        ddeath = ddeath || decode(p).metrics_size() == 0; // DDEATH: no metric
    EXPECT_TRUE(ddeath);
    (*publisher).reset();
}

TEST(SparkplugPublisher, WithoutABrokerItDropsAndStopsInBoundedTime) {
    fima::server::ResultBus bus;
    FleetOptions o;
    o.mqtt = optionsFor(freePort(), "fima-nobroker"); // nothing listens there
    o.mqtt.reconnect_max = std::chrono::seconds(30);
    o.node_id = "unit";
    o.cameras = {{1, "cam1"}};
    auto publisher = FleetPublisher::create(o, bus, {}, {});
    ASSERT_TRUE(publisher);
    (*publisher)->start();
    std::this_thread::sleep_for(1500ms); // into the back-off
    const auto status = (*publisher)->status();
    EXPECT_NE(status["state"], "connected");
    EXPECT_FALSE(status["last_error"].is_null());
    const auto t0 = std::chrono::steady_clock::now();
    (*publisher)->stop();
    EXPECT_LT(std::chrono::steady_clock::now() - t0, 2500ms);
}

TEST(MqttConnection, InboundCapOutboundBoundAndDisconnectedDrops) {
    Broker broker;
    if (!broker.up()) GTEST_SKIP() << "mosquitto is not installed (packaging/install-deps.sh)";
    MqttOptions small = optionsFor(broker.port(), "fima-small");
    small.max_inbound_bytes = 100;
    auto c = MqttConnection::create(small, {});
    ASSERT_TRUE(c);
    MqttConnection& conn = **c;
    EXPECT_EQ(conn.publish("t/x", "early", 0, false), PublishOutcome::Disconnected);
    std::atomic<int> got{0};
    conn.subscribe("t/#", [&](std::string_view p) {
        EXPECT_LE(p.size(), 100U);
        got += 1;
    });
    ASSERT_TRUE(conn.start());
    for (int k = 0; k < 250 && conn.state() != MqttState::Connected; ++k)
        std::this_thread::sleep_for(20ms);
    ASSERT_EQ(conn.state(), MqttState::Connected);
    std::this_thread::sleep_for(100ms);

    Collector sender(broker.port(), "unused/none");
    EXPECT_EQ(sender.connection().publish("t/a", std::string(50, 'a'), 1, false), PublishOutcome::Sent);
    EXPECT_EQ(sender.connection().publish("t/b", std::string(200, 'b'), 1, false), PublishOutcome::Sent);
    for (int k = 0; k < 250 && conn.stats().inbound + conn.stats().inbound_dropped < 2; ++k)
        std::this_thread::sleep_for(20ms);
    EXPECT_EQ(got.load(), 1);
    EXPECT_EQ(conn.stats().inbound_dropped, 1U);
    EXPECT_NE(conn.stats().last_error.find("200 bytes"), std::string::npos) << conn.stats().last_error;
    EXPECT_EQ(conn.stats().dropped_disconnected, 1U);
    conn.stop(200ms);

    MqttOptions none = optionsFor(broker.port(), "fima-none");
    none.max_in_flight = 0; // nothing may be in flight: every publish refused as a full queue
    auto d = MqttConnection::create(none, {});
    ASSERT_TRUE(d);
    ASSERT_TRUE((*d)->start());
    for (int k = 0; k < 250 && (*d)->state() != MqttState::Connected; ++k)
        std::this_thread::sleep_for(20ms);
    EXPECT_EQ((*d)->publish("t/c", "x", 0, false), PublishOutcome::QueueFull);
    EXPECT_EQ((*d)->stats().dropped_queue_full, 1U);
}

TEST(MqttConnection, RefusesBadOptions) {
    MqttOptions o = optionsFor(1883, "has space");
    EXPECT_FALSE(MqttConnection::create(o, {}));
    o = optionsFor(1883, "ok");
    o.keepalive_s = 1;
    EXPECT_FALSE(MqttConnection::create(o, {}));
    o = optionsFor(1883, "ok");
    o.broker.tls = true;
    o.ca_file = "/nonexistent/ca.pem";
    auto c = MqttConnection::create(o, {});
    ASSERT_FALSE(c);
    EXPECT_EQ(c.error().message.find("/nonexistent"), std::string::npos) << "no path in the error";
}
