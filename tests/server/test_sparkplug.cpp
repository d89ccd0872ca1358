// The Sparkplug B functions (server/fleet/sparkplug.hpp), the names (mqtt_names.hpp), the rate
// limit (publish_rate.hpp) and the JSON mode's payloads (fleet_json.hpp): pure, no broker. Every
// payload is decoded back with the classes protoc generated from the same sparkplug_b.proto.
#include <gtest/gtest.h>

#include <set>

#include "server/fleet/fleet_json.hpp"
#include "server/fleet/mqtt_names.hpp"
#include "server/fleet/publish_rate.hpp"
#include "server/fleet/sparkplug.hpp"
#include "server/store/settings.hpp"
#include "sparkplug_b.pb.h"

using namespace fima::fleet;
namespace pb = org::eclipse::tahu::protobuf;
using namespace std::chrono_literals;

namespace {

pb::Payload decode(const std::string& bytes) {
    pb::Payload p;
    EXPECT_TRUE(p.ParseFromString(bytes));
    return p;
}

const pb::Payload::Metric* byName(const pb::Payload& p, std::string_view name) {
    for (const auto& m : p.metrics())
        if (m.name() == name) return &m;
    return nullptr;
}

CameraSnapshot cameraStatus() {
    CameraSnapshot s;
    s.number = 1;
    s.name = "front";
    s.ready = true;
    s.light_on = true;
    s.counters.reads = 280;
    s.counters.no_reads = 20;
    s.counters.dropped_frames = 2;
    s.counters.skipped_frames = 1;
    s.counters.fps = 59.5;
    s.counters.latency_ms_p50 = 12.5;
    s.counters.latency_ms_p99 = 40.25;
    s.read_ratio = 280.0 / 300.0;
    return s;
}

CameraResult aRead() {
    CameraResult r;
    r.state = "valid_pose";
    r.result.sequence = 4242;
    r.result.capture_time_ms = 1'700'000'000'123ULL;
    r.result.payload = "DAH-pattern";
    r.result.read_by = fima::protocol::ReadBy::DataMatrix;
    r.result.id_top_right = 134;
    r.result.id_bottom_left = 479;
    r.result.submarker_mask = 0xF;
    r.result.pose_valid = true;
    r.result.docking_valid = true;
    r.result.pose_status = 0;
    r.result.corners = 16;
    r.result.x_mm = 0.8;
    r.result.y_mm = -0.2;
    r.result.z_mm = 123.9;
    r.result.roll_deg = 179.88;
    r.result.pitch_deg = -0.42;
    r.result.yaw_deg = 0.01;
    r.result.sd_x_mm = 0.01;
    r.result.sd_y_mm = 0.02;
    r.result.sd_z_mm = 0.3;
    r.result.sd_rx_deg = 0.1;
    r.result.sd_ry_deg = 0.2;
    r.result.sd_rz_deg = 0.05;
    r.result.dock_x_mm = 123.9;
    r.result.dock_y_mm = -0.8;
    r.result.dock_theta_deg = 0.42;
    r.result.dock_sd_x_mm = 0.3;
    r.result.dock_sd_y_mm = 0.02;
    r.result.dock_sd_theta_deg = 0.05;
    r.result.rms_px = 0.085;
    r.result.latency_ms = 30;
    return r;
}

} // namespace

TEST(SparkplugTopics, NodeAndDeviceTopics) {
    EXPECT_EQ(nodeTopic("FiMa", MessageType::NBirth, "reader-7"), "spBv1.0/FiMa/NBIRTH/reader-7");
    EXPECT_EQ(nodeTopic("FiMa", MessageType::NDeath, "reader-7"), "spBv1.0/FiMa/NDEATH/reader-7");
    EXPECT_EQ(nodeTopic("FiMa", MessageType::NData, "reader-7"), "spBv1.0/FiMa/NDATA/reader-7");
    EXPECT_EQ(nodeTopic("FiMa", MessageType::NCmd, "reader-7"), "spBv1.0/FiMa/NCMD/reader-7");
    EXPECT_EQ(deviceTopic("FiMa", MessageType::DBirth, "reader-7", "front"), "spBv1.0/FiMa/DBIRTH/reader-7/front");
    EXPECT_EQ(deviceTopic("FiMa", MessageType::DData, "reader-7", "front"), "spBv1.0/FiMa/DDATA/reader-7/front");
    EXPECT_EQ(deviceTopic("FiMa", MessageType::DDeath, "reader-7", "front"), "spBv1.0/FiMa/DDEATH/reader-7/front");
    EXPECT_EQ(deviceTopic("FiMa", MessageType::DCmd, "reader-7", "front"), "spBv1.0/FiMa/DCMD/reader-7/front");
    EXPECT_EQ(jsonNodeTopic("reader-7"), "fima/reader-7/status");
    EXPECT_EQ(jsonCameraTopic("reader-7", "front", "result"), "fima/reader-7/front/result");
}

TEST(SparkplugIds, ForbiddenCharactersAreRefusedOrReplaced) {
    EXPECT_TRUE(checkSparkplugId("FiMa", "group"));
    EXPECT_TRUE(checkSparkplugId("Halle-3.Dock_7", "group"));
    EXPECT_TRUE(checkSparkplugId("Pr\xC3\xBC"
                                 "fstand",
                                 "node")); // UTF-8
    for (const std::string& bad : std::vector<std::string>{"", "a/b", "a+b", "a#b", "a b", std::string("a\0b", 3),
                                                           "tab\tx", std::string(65, 'x'), std::string("\xC3", 1)}) {
        auto s = checkSparkplugId(bad, "mqtt.node_id");
        EXPECT_FALSE(s) << bad;
        if (!s) { EXPECT_EQ(s.error().message.rfind("mqtt.node_id", 0), 0U) << s.error().message; }
    }
    EXPECT_EQ(sanitizeSparkplugId("dock/7 #a+b"), "dock_7__a_b");
    EXPECT_EQ(sanitizeSparkplugId(""), "reader");
    EXPECT_EQ(sanitizeSparkplugId(std::string("\xFF"
                                              "x",
                                              2)),
              "_x");
    const std::string long_utf8 = std::string(63, 'a') + "\xC3\xBC"; // 65 bytes: the two-byte char cut whole
    EXPECT_EQ(sanitizeSparkplugId(long_utf8), std::string(63, 'a'));
    for (const std::string& s :
         std::vector<std::string>{"dock/7 #a+b", std::string(300, '/'), long_utf8, std::string("\x01\x02", 2)})
        EXPECT_TRUE(checkSparkplugId(sanitizeSparkplugId(s), "x")) << s;
    EXPECT_TRUE(checkClientId("fima-reader-7"));
    EXPECT_FALSE(checkClientId(""));
    EXPECT_FALSE(checkClientId("a b"));
    EXPECT_FALSE(checkClientId(std::string(65, 'c')));
}

TEST(BrokerUrl, ParsesMqttAndMqtts) {
    auto a = parseBrokerUrl("mqtt://broker.plant.local");
    ASSERT_TRUE(a);
    EXPECT_FALSE(a->tls);
    EXPECT_EQ(a->host, "broker.plant.local");
    EXPECT_EQ(a->port, 1883);
    auto b = parseBrokerUrl("mqtts://10.0.0.5:8884/");
    ASSERT_TRUE(b);
    EXPECT_TRUE(b->tls);
    EXPECT_EQ(b->host, "10.0.0.5");
    EXPECT_EQ(b->port, 8884);
    EXPECT_EQ(b->endpoint(), "10.0.0.5:8884");
    auto c = parseBrokerUrl("mqtts://[fd00::1]");
    ASSERT_TRUE(c);
    EXPECT_EQ(c->host, "fd00::1");
    EXPECT_EQ(c->port, 8883);
    EXPECT_EQ(c->endpoint(), "[fd00::1]:8883");
    auto d = parseBrokerUrl("mqtt://127.0.0.1:1");
    ASSERT_TRUE(d);
    EXPECT_EQ(d->port, 1);
}

TEST(BrokerUrl, RefusesWhatIsNotOne) {
    for (const std::string& bad : std::vector<std::string>{
             "", "broker:1883", "tcp://broker", "http://broker", "mqtt://", "mqtt://:1883", "mqtt://broker:0",
             "mqtt://broker:65536", "mqtt://broker:", "mqtt://broker:12ab", "mqtt://broker/path", "mqtt://broker?x=1",
             "mqtt://user:secret@broker", "mqtt://[::1", "mqtt://[not-v6]:1883", "mqtt://bro ker", "mqtt://-broker",
             "mqtt://" + std::string(300, 'a')}) {
        auto u = parseBrokerUrl(bad);
        EXPECT_FALSE(u) << bad;
        if (!u) {
            EXPECT_NE(u.error().message.find("mqtt://host[:port]"), std::string::npos) << u.error().message;
            EXPECT_EQ(u.error().message.find("secret"), std::string::npos) << "no credentials echoed";
            EXPECT_LT(u.error().message.size(), 300U);
        }
    }
}

TEST(SparkplugSettings, TheMqttSettingsCheckTheirValues) {
    using fima::server::validateSetting;
    EXPECT_TRUE(validateSetting("mqtt.broker", ""));
    EXPECT_TRUE(validateSetting("mqtt.broker", "mqtts://broker:8883"));
    EXPECT_FALSE(validateSetting("mqtt.broker", "broker:1883"));
    EXPECT_TRUE(validateSetting("mqtt.mode", "json"));
    EXPECT_FALSE(validateSetting("mqtt.mode", "xml"));
    EXPECT_FALSE(validateSetting("mqtt.group_id", ""));
    EXPECT_FALSE(validateSetting("mqtt.group_id", "a/b"));
    EXPECT_TRUE(validateSetting("mqtt.node_id", ""));
    EXPECT_FALSE(validateSetting("mqtt.node_id", "dock#1"));
    EXPECT_FALSE(validateSetting("mqtt.client_id", "with space"));
    EXPECT_FALSE(validateSetting("mqtt.password_file", "relative/path"));
    EXPECT_FALSE(validateSetting("mqtt.max_rate_hz", 0));
    EXPECT_FALSE(validateSetting("mqtt.keepalive_s", 1));
    EXPECT_EQ(fima::server::defaultOf(fima::server::setting::kMqttGroupId), "FiMa");
    EXPECT_EQ(fima::server::defaultOf(fima::server::setting::kMqttBroker), "");
}

TEST(SparkplugPayloads, NodeBirthHasBdSeqRebirthAndEveryNodeMetric) {
    ReaderSnapshot snap;
    snap.uptime_s = 77;
    snap.store_state = "ok";
    snap.clock = "synchronised";
    snap.cameras.push_back(cameraStatus());
    const auto metrics = nodeMetrics(NodeInfo{"0.1.0", 1}, snap);
    const pb::Payload p = decode(encodeNodeBirth(5, metrics, 0, 1000));
    EXPECT_EQ(p.seq(), 0U);
    EXPECT_EQ(p.timestamp(), 1000U);
    ASSERT_EQ(p.metrics_size(), static_cast<int>(metrics.size()) + 1);
    const auto& bd = p.metrics(0);
    EXPECT_EQ(bd.name(), "bdSeq");
    EXPECT_EQ(bd.datatype(), static_cast<unsigned>(pb::UInt64));
    EXPECT_EQ(bd.long_value(), 5U);
    const auto* rebirth = byName(p, "Node Control/Rebirth");
    ASSERT_NE(rebirth, nullptr);
    EXPECT_EQ(rebirth->datatype(), static_cast<unsigned>(pb::Boolean));
    EXPECT_FALSE(rebirth->boolean_value());
    EXPECT_EQ(rebirth->alias(), kRebirthAlias);
    EXPECT_EQ(byName(p, "Properties/Version")->string_value(), "0.1.0");
    EXPECT_EQ(byName(p, "Properties/Cameras")->int_value(), 1U);
    EXPECT_EQ(byName(p, "Status/Uptime s")->long_value(), 77U);
    EXPECT_FALSE(byName(p, "Status/Store fault")->boolean_value());
    EXPECT_EQ(byName(p, "Status/Clock")->string_value(), "synchronised");
    for (const auto& m : p.metrics()) {
        EXPECT_TRUE(m.has_name());
        EXPECT_TRUE(m.has_datatype());
        EXPECT_TRUE(m.has_timestamp());
        EXPECT_NE(m.value_case(), pb::Payload::Metric::VALUE_NOT_SET) << m.name();
    }
}

TEST(SparkplugPayloads, DeviceBirthCarriesEveryValue) {
    const auto metrics = cameraMetrics(1, cameraStatus(), aRead());
    const pb::Payload p = decode(encodeDeviceBirth(metrics, 1, 2000));
    EXPECT_EQ(p.seq(), 1U);
    ASSERT_EQ(p.metrics_size(), static_cast<int>(metrics.size()));
    for (int k = 0; k < p.metrics_size(); ++k) {
        const auto& m = p.metrics(k);
        EXPECT_EQ(m.name(), metrics[static_cast<std::size_t>(k)].name);
        EXPECT_EQ(m.alias(), metrics[static_cast<std::size_t>(k)].alias);
        EXPECT_EQ(m.datatype(), static_cast<unsigned>(metrics[static_cast<std::size_t>(k)].type));
    }
    const auto s = [&](std::string_view n) { return byName(p, n)->string_value(); };
    const auto f = [&](std::string_view n) { return byName(p, n)->double_value(); };
    const auto b = [&](std::string_view n) { return byName(p, n)->boolean_value(); };
    const auto u = [&](std::string_view n) {
        const auto* m = byName(p, n);
        return m->value_case() == pb::Payload::Metric::kLongValue ? m->long_value() : std::uint64_t{m->int_value()};
    };
    EXPECT_EQ(s("Read/State"), "valid_pose");
    EXPECT_EQ(s("Read/Payload"), "DAH-pattern");
    EXPECT_EQ(s("Read/Read by"), "dm+aruco");
    EXPECT_EQ(u("Read/ArUco id top right"), 134U);
    EXPECT_EQ(u("Read/ArUco id bottom left"), 479U);
    EXPECT_EQ(u("Read/Sub-markers"), 15U);
    EXPECT_EQ(u("Read/Sequence"), 4242U);
    EXPECT_DOUBLE_EQ(f("Read/Latency ms"), 30);
    EXPECT_TRUE(b("Pose/Valid"));
    EXPECT_EQ(s("Pose/Status"), "valid");
    EXPECT_FALSE(b("Pose/Ambiguous"));
    EXPECT_EQ(u("Pose/Corners"), 16U);
    EXPECT_DOUBLE_EQ(f("Pose/X mm"), 0.8);
    EXPECT_DOUBLE_EQ(f("Pose/Y mm"), -0.2);
    EXPECT_DOUBLE_EQ(f("Pose/Z mm"), 123.9);
    EXPECT_DOUBLE_EQ(f("Pose/Roll deg"), 179.88);
    EXPECT_DOUBLE_EQ(f("Pose/Pitch deg"), -0.42);
    EXPECT_DOUBLE_EQ(f("Pose/Yaw deg"), 0.01);
    EXPECT_DOUBLE_EQ(f("Pose/SD X mm"), 0.01);
    EXPECT_DOUBLE_EQ(f("Pose/SD Y mm"), 0.02);
    EXPECT_DOUBLE_EQ(f("Pose/SD Z mm"), 0.3);
    EXPECT_DOUBLE_EQ(f("Pose/SD Rx deg"), 0.1);
    EXPECT_DOUBLE_EQ(f("Pose/SD Ry deg"), 0.2);
    EXPECT_DOUBLE_EQ(f("Pose/SD Rz deg"), 0.05);
    EXPECT_DOUBLE_EQ(f("Pose/RMS px"), 0.085);
    EXPECT_TRUE(b("Docking/Valid"));
    EXPECT_DOUBLE_EQ(f("Docking/X mm"), 123.9);
    EXPECT_DOUBLE_EQ(f("Docking/Y mm"), -0.8);
    EXPECT_DOUBLE_EQ(f("Docking/Theta deg"), 0.42);
    EXPECT_DOUBLE_EQ(f("Docking/SD X mm"), 0.3);
    EXPECT_DOUBLE_EQ(f("Docking/SD Y mm"), 0.02);
    EXPECT_DOUBLE_EQ(f("Docking/SD Theta deg"), 0.05);
    EXPECT_TRUE(b("Status/Ready"));
    EXPECT_FALSE(b("Status/Fault"));
    EXPECT_FALSE(b("Status/Finished"));
    EXPECT_TRUE(b("Status/Light on"));
    EXPECT_FALSE(b("Faults/Camera"));
    EXPECT_FALSE(b("Faults/Image degraded"));
    EXPECT_FALSE(b("Faults/Light"));
    EXPECT_FALSE(b("Faults/Calibration mismatch"));
    EXPECT_FALSE(b("Faults/Pose unavailable"));
    EXPECT_EQ(u("Counters/Results"), 300U);
    EXPECT_EQ(u("Counters/Reads"), 280U);
    EXPECT_EQ(u("Counters/No-reads"), 20U);
    EXPECT_EQ(u("Counters/Dropped"), 2U);
    EXPECT_EQ(u("Counters/Skipped"), 1U);
    EXPECT_DOUBLE_EQ(f("Rates/Results per s"), 59.5);
    EXPECT_DOUBLE_EQ(f("Rates/Read ratio"), 280.0 / 300.0);
    EXPECT_DOUBLE_EQ(f("Latency/p50 ms"), 12.5);
    EXPECT_DOUBLE_EQ(f("Latency/p99 ms"), 40.25);
    // The result's metrics carry its capture time, the others the message's.
    EXPECT_EQ(byName(p, "Read/Payload")->timestamp(), 1'700'000'000'123ULL);
    EXPECT_EQ(byName(p, "Status/Ready")->timestamp(), 2000U);
}

TEST(SparkplugPayloads, NoIdIsMinusOneInTwosComplement) {
    CameraResult none; // no read: ids -1
    none.result.id_top_right = -1;
    none.result.id_bottom_left = -1;
    const pb::Payload p = decode(encodeDeviceBirth(cameraMetrics(1, cameraStatus(), none), 1, 1));
    EXPECT_EQ(byName(p, "Read/ArUco id top right")->int_value(), 0xFFFFFFFFU);
    EXPECT_EQ(static_cast<std::int32_t>(byName(p, "Read/ArUco id bottom left")->int_value()), -1);
    EXPECT_EQ(byName(p, "Read/State")->string_value(), "no_read");
    EXPECT_EQ(byName(p, "Read/Payload")->string_value(), "");
}

TEST(SparkplugPayloads, AliasesAreUniqueAcrossTheNodeAndItsDevices) {
    std::set<std::uint64_t> aliases;
    std::set<std::string> names;
    std::size_t count = 0;
    for (const Metric& m : nodeMetrics(NodeInfo{"v", 4}, ReaderSnapshot{})) {
        aliases.insert(m.alias);
        count += 1;
    }
    for (int camera = 1; camera <= 4; ++camera) {
        names.clear();
        for (const Metric& m : cameraMetrics(camera, cameraStatus(), aRead())) {
            aliases.insert(m.alias);
            names.insert(std::string(m.name));
            count += 1;
        }
        EXPECT_EQ(names.size(), cameraMetrics(camera, cameraStatus(), aRead()).size()) << "a name twice";
    }
    EXPECT_EQ(aliases.size(), count);
    EXPECT_EQ(aliases.count(0), 0U);
    // The same aliases whatever the values.
    const auto a = cameraMetrics(2, cameraStatus(), aRead());
    const auto b = cameraMetrics(2, CameraSnapshot{}, CameraResult{});
    ASSERT_EQ(a.size(), b.size());
    for (std::size_t k = 0; k < a.size(); ++k)
        EXPECT_EQ(a[k].alias, b[k].alias);
}

TEST(SparkplugPayloads, DataCarriesOnlyTheChangedMetricsByAlias) {
    const auto before = cameraMetrics(1, cameraStatus(), aRead());
    CameraResult moved = aRead();
    moved.result.x_mm = 1.25;
    moved.result.sequence += 1;
    moved.result.latency_ms = 31;
    CameraSnapshot status = cameraStatus();
    status.counters.reads += 1; // a counter: not without with_counters
    const auto after = cameraMetrics(1, status, moved);
    const auto which = changedMetrics(after, before, false);
    ASSERT_EQ(which.size(), 3U); // x, and along with it the sequence and the latency
    const pb::Payload p = decode(encodeData(after, which, 9, 3000));
    EXPECT_EQ(p.seq(), 9U);
    std::set<std::uint64_t> got;
    for (const auto& m : p.metrics()) {
        EXPECT_FALSE(m.has_name()) << "DDATA by alias alone";
        EXPECT_FALSE(m.has_datatype());
        got.insert(m.alias());
        if (m.alias() == 1000 + 13) {
            EXPECT_DOUBLE_EQ(m.double_value(), 1.25); // Pose/X mm
        }
    }
    const auto alias_of = [&](std::string_view name) {
        for (const Metric& m : after)
            if (m.name == name) return m.alias;
        return std::uint64_t{0};
    };
    EXPECT_EQ(alias_of("Pose/X mm"), 1013U);
    EXPECT_EQ(got,
              (std::set<std::uint64_t>{alias_of("Pose/X mm"), alias_of("Read/Sequence"), alias_of("Read/Latency ms")}));
    // With the counters: the counter too.
    EXPECT_EQ(changedMetrics(after, before, true).size(), 5U); // + Counters/Results, Counters/Reads (ratio unchanged)
    // A new sequence alone is no change.
    CameraResult same = aRead();
    same.result.sequence += 5;
    EXPECT_TRUE(changedMetrics(cameraMetrics(1, cameraStatus(), same), before, false).empty());
    // A fault is a change, without the result's followers.
    CameraSnapshot faulty = cameraStatus();
    faulty.fault = true;
    faulty.camera_fault = true;
    EXPECT_EQ(changedMetrics(cameraMetrics(1, faulty, same), before, false).size(), 2U);
    EXPECT_TRUE(changedMetrics(before, before, true).empty());
}

TEST(SparkplugPayloads, DeathsAndTheSequence) {
    const pb::Payload nd = decode(encodeNodeDeath(17, 5000));
    EXPECT_FALSE(nd.has_seq()) << "NDEATH carries no seq";
    ASSERT_EQ(nd.metrics_size(), 1);
    EXPECT_EQ(nd.metrics(0).name(), "bdSeq");
    EXPECT_EQ(nd.metrics(0).datatype(), static_cast<unsigned>(pb::UInt64));
    EXPECT_EQ(nd.metrics(0).long_value(), 17U);
    const pb::Payload dd = decode(encodeDeviceDeath(200, 5000));
    EXPECT_EQ(dd.seq(), 200U);
    EXPECT_EQ(dd.metrics_size(), 0);

    SeqCounter seq;
    EXPECT_EQ(seq.birth(), 0U);
    for (std::uint64_t k = 1; k <= 255; ++k)
        EXPECT_EQ(seq.next(), k);
    EXPECT_EQ(seq.peek(), 0U);
    EXPECT_EQ(seq.next(), 0U); // wraps
    EXPECT_EQ(seq.next(), 1U);
    EXPECT_EQ(seq.birth(), 0U); // a rebirth starts again
    EXPECT_EQ(seq.next(), 1U);
}

TEST(SparkplugCommands, RebirthByNameOrAlias) {
    pb::Payload p;
    p.set_timestamp(1);
    auto* m = p.add_metrics();
    m->set_name("Node Control/Rebirth");
    m->set_datatype(pb::Boolean);
    m->set_boolean_value(true);
    auto cmd = decodeNodeCommand(p.SerializeAsString());
    ASSERT_TRUE(cmd);
    EXPECT_EQ(*cmd, NodeCommand::Rebirth);

    pb::Payload byAlias;
    auto* a = byAlias.add_metrics();
    a->set_alias(kRebirthAlias);
    a->set_boolean_value(true);
    EXPECT_EQ(*decodeNodeCommand(byAlias.SerializeAsString()), NodeCommand::Rebirth);

    m->set_boolean_value(false);
    EXPECT_EQ(*decodeNodeCommand(p.SerializeAsString()), NodeCommand::None);
    pb::Payload other;
    auto* o = other.add_metrics();
    o->set_name("Node Control/Reboot");
    o->set_boolean_value(true);
    EXPECT_EQ(*decodeNodeCommand(other.SerializeAsString()), NodeCommand::None);
    pb::Payload wrong_type;
    auto* w = wrong_type.add_metrics();
    w->set_name("Node Control/Rebirth");
    w->set_string_value("true");
    EXPECT_EQ(*decodeNodeCommand(wrong_type.SerializeAsString()), NodeCommand::None);
    EXPECT_EQ(*decodeNodeCommand(""), NodeCommand::None); // an empty payload is a valid, empty message
}

TEST(SparkplugCommands, MalformedInputIsRefusedWithoutThrowing) {
    const std::vector<std::string> malformed{std::string("\xFF\xFF\xFF\xFF", 4),
                                             std::string("\x12\x05\x0a\x03"
                                                         "ab",
                                                         6),
                                             std::string("\x0a", 1),
                                             std::string("\x08\x80\x80\x80\x80\x80\x80\x80\x80\x80\x80", 11)};
    for (const std::string& bad : malformed) {
        auto cmd = decodeNodeCommand(bad);
        EXPECT_FALSE(cmd);
        if (!cmd) { EXPECT_NE(cmd.error().message.find("NCMD refused"), std::string::npos); }
    }
    EXPECT_FALSE(decodeNodeCommand(std::string(kMaxCommandBytes + 1, '\0')));
    pb::Payload many;
    for (int k = 0; k <= kMaxCommandMetrics; ++k)
        many.add_metrics()->set_alias(99);
    EXPECT_FALSE(decodeNodeCommand(many.SerializeAsString()));
}

TEST(PublishRate, ChangesAtMostMaxRateAndCountersEveryInterval) {
    const RateLimits l = rateLimits(10, 5s);
    EXPECT_EQ(l.min_interval, std::chrono::duration_cast<FleetClock::duration>(100ms));
    const FleetClock::time_point t0{};
    DataClock c;
    auto d = decideData(c, false, t0 + 1s, l);
    EXPECT_TRUE(d.send); // counters never looked at: due
    EXPECT_TRUE(d.counters);
    c.last_data = t0 + 1s;
    c.last_counters = t0 + 1s;
    d = decideData(c, true, t0 + 1s + 40ms, l); // a change too soon
    EXPECT_FALSE(d.send);
    EXPECT_EQ(d.next, t0 + 1s + 100ms);
    d = decideData(c, true, t0 + 1s + 100ms, l);
    EXPECT_TRUE(d.send);
    EXPECT_FALSE(d.counters);
    d = decideData(c, false, t0 + 3s, l); // nothing changed, counters not due
    EXPECT_FALSE(d.send);
    EXPECT_EQ(d.next, t0 + 6s);
    d = decideData(c, false, t0 + 6s, l);
    EXPECT_TRUE(d.send);
    EXPECT_TRUE(d.counters);
    // 60 changes a second for 10 s give at most 10 Hz.
    DataClock run;
    int sent = 0;
    for (int frame = 0; frame < 600; ++frame) {
        const auto now = t0 + std::chrono::microseconds(frame * 16667);
        const auto dd = decideData(run, true, now, l);
        if (!dd.send) continue;
        sent += 1;
        run.last_data = now;
        if (dd.counters) run.last_counters = now;
    }
    EXPECT_LE(sent, 101);
    EXPECT_GE(sent, 90);
    EXPECT_EQ(rateLimits(0, 5s).min_interval, std::chrono::duration_cast<FleetClock::duration>(100s)); // clamped
}

TEST(PublishRate, LogThrottleSaysWhatItHeldBack) {
    LogThrottle t(60s);
    const FleetClock::time_point t0{};
    std::uint64_t held = 0;
    EXPECT_TRUE(t.allow(t0, held));
    EXPECT_EQ(held, 0U);
    EXPECT_FALSE(t.allow(t0 + 1s, held));
    EXPECT_FALSE(t.allow(t0 + 2s, held));
    EXPECT_TRUE(t.allow(t0 + 61s, held));
    EXPECT_EQ(held, 2U);
    EXPECT_TRUE(t.allow(t0 + 200s, held));
    EXPECT_EQ(held, 0U);
}

TEST(FleetJson, PayloadsNameTheirFields) {
    const auto r = jsonResult("front", aRead());
    EXPECT_EQ(r["payload"], "DAH-pattern");
    EXPECT_EQ(r["state"], "valid_pose");
    EXPECT_EQ(r["id_top_right"], 134);
    EXPECT_EQ(r["pose"]["valid"], true);
    EXPECT_DOUBLE_EQ(r["pose"]["z_mm"].get<double>(), 123.9);
    EXPECT_DOUBLE_EQ(r["docking"]["theta_deg"].get<double>(), 0.42);
    const auto s = jsonCameraStatus("front", cameraStatus());
    EXPECT_EQ(s["counters"]["reads"], 280);
    EXPECT_EQ(s["faults"]["camera"], false);
    const auto n = jsonNodeStatus(NodeInfo{"0.1.0", 1}, ReaderSnapshot{}, {"front"});
    EXPECT_EQ(n["state"], "online");
    EXPECT_EQ(n["cameras"][0], "front");
    EXPECT_EQ(nlohmann::json::parse(jsonOffline())["state"], "offline");
}
