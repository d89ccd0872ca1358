#include "server/fleet/sparkplug.hpp"

#include <new>

#include "core/detect/detection.hpp"
#include "sparkplug_b.pb.h"

namespace fima::fleet {
namespace {

namespace pb = org::eclipse::tahu::protobuf;

// A table of metrics with their aliases from `base` + 1 on, in the order they are added.
class MetricTable {
  public:
    explicit MetricTable(std::uint64_t base) : base_(base) {}
    void add(std::string_view name, MetricType type, MetricGroup group, MetricValue value, bool triggers = true,
             std::uint64_t timestamp_ms = 0) {
        Metric m;
        m.name = name;
        m.alias = base_ + metrics_.size() + 1;
        m.type = type;
        m.group = group;
        m.triggers = triggers;
        m.value = std::move(value);
        m.timestamp_ms = timestamp_ms;
        metrics_.push_back(std::move(m));
    }
    std::vector<Metric> take() { return std::move(metrics_); }

  private:
    std::uint64_t base_;
    std::vector<Metric> metrics_;
};

// The detector's names of how a payload was read; the two enums keep the same numbers
// (tests/server/test_reader_result_from_frame.cpp).
std::string readByName(protocol::ReadBy r) {
    if (static_cast<int>(r) > static_cast<int>(detect::ReadBy::RegistrySymbol)) return "unknown";
    return std::string(detect::readByName(static_cast<detect::ReadBy>(r)));
}

void setValue(pb::Payload::Metric& m, MetricType type, const MetricValue& v) {
    switch (type) {
    case MetricType::Int32: // the two's complement in the uint32 (Sparkplug 3.0 §6.4.16)
        m.set_int_value(static_cast<std::uint32_t>(static_cast<std::int32_t>(std::get<std::int64_t>(v))));
        break;
    case MetricType::UInt8:
    case MetricType::UInt32:
        m.set_int_value(static_cast<std::uint32_t>(std::get<std::uint64_t>(v)));
        break;
    case MetricType::UInt64:
        m.set_long_value(std::get<std::uint64_t>(v));
        break;
    case MetricType::Double:
        m.set_double_value(std::get<double>(v));
        break;
    case MetricType::Boolean:
        m.set_boolean_value(std::get<bool>(v));
        break;
    case MetricType::String:
        m.set_string_value(std::get<std::string>(v));
        break;
    }
}

void addMetric(pb::Payload& p, const Metric& metric, bool birth, std::uint64_t now_ms) {
    pb::Payload::Metric* m = p.add_metrics();
    if (birth) {
        m->set_name(std::string(metric.name));
        m->set_datatype(static_cast<std::uint32_t>(metric.type));
    }
    m->set_alias(metric.alias);
    m->set_timestamp(metric.timestamp_ms != 0 ? metric.timestamp_ms : now_ms);
    setValue(*m, metric.type, metric.value);
}

std::string serialise(const pb::Payload& p) {
    std::string out;
    p.SerializeToString(&out);
    return out;
}

} // namespace

std::string_view messageTypeName(MessageType t) {
    switch (t) {
    case MessageType::NBirth:
        return "NBIRTH";
    case MessageType::NDeath:
        return "NDEATH";
    case MessageType::NData:
        return "NDATA";
    case MessageType::NCmd:
        return "NCMD";
    case MessageType::DBirth:
        return "DBIRTH";
    case MessageType::DDeath:
        return "DDEATH";
    case MessageType::DData:
        return "DDATA";
    case MessageType::DCmd:
        return "DCMD";
    }
    return "?";
}

std::string nodeTopic(std::string_view group, MessageType type, std::string_view node) {
    std::string t(kSparkplugNamespace);
    t += '/';
    t += group;
    t += '/';
    t += messageTypeName(type);
    t += '/';
    t += node;
    return t;
}

std::string deviceTopic(std::string_view group, MessageType type, std::string_view node, std::string_view device) {
    std::string t = nodeTopic(group, type, node);
    t += '/';
    t += device;
    return t;
}

std::vector<Metric> nodeMetrics(const NodeInfo& info, const ReaderSnapshot& s) {
    MetricTable t(0);
    t.add(kRebirthMetric, MetricType::Boolean, MetricGroup::Constant, false); // alias 1 = kRebirthAlias
    t.add("Properties/Version", MetricType::String, MetricGroup::Constant, info.version);
    t.add("Properties/Cameras", MetricType::UInt32, MetricGroup::Constant,
          static_cast<std::uint64_t>(info.cameras < 0 ? 0 : info.cameras));
    t.add("Status/Uptime s", MetricType::UInt64, MetricGroup::Counter, static_cast<std::uint64_t>(s.uptime_s));
    t.add("Status/Store fault", MetricType::Boolean, MetricGroup::Status, s.store_fault);
    t.add("Status/Store state", MetricType::String, MetricGroup::Status, s.store_state);
    t.add("Status/Clock", MetricType::String, MetricGroup::Status, s.clock);
    return t.take();
}

std::vector<Metric> cameraMetrics(int camera, const CameraSnapshot& st, const CameraResult& latest) {
    const protocol::ReaderResult& r = latest.result;
    const std::uint64_t at = r.capture_time_ms; // 0 (unknown): the message's time
    MetricTable t(static_cast<std::uint64_t>(camera) * 1000);
    const auto R = MetricGroup::Result;
    const auto S = MetricGroup::Status;
    const auto C = MetricGroup::Counter;
    const auto d = [](double v) { return MetricValue(v); };
    const auto i = [](std::int64_t v) { return MetricValue(v); };
    const auto u = [](std::uint64_t v) { return MetricValue(v); };
    // The latest result (docs/modbus.md registers 0-91, the same values).
    t.add("Read/State", MetricType::String, R, latest.state, true, at);
    t.add("Read/Payload", MetricType::String, R, r.payload, true, at);
    t.add("Read/Read by", MetricType::String, R, readByName(r.read_by), true, at);
    t.add("Read/ArUco id top right", MetricType::Int32, R, i(r.id_top_right), true, at);
    t.add("Read/ArUco id bottom left", MetricType::Int32, R, i(r.id_bottom_left), true, at);
    t.add("Read/Sub-markers", MetricType::UInt8, R, u(r.submarker_mask), true, at);
    t.add("Read/Sequence", MetricType::UInt64, R, u(r.sequence), false, at);
    t.add("Read/Latency ms", MetricType::Double, R, d(r.latency_ms), false, at);
    t.add("Pose/Valid", MetricType::Boolean, R, r.pose_valid, true, at);
    t.add("Pose/Status", MetricType::String, R, std::string(protocol::poseStatusName(r.pose_status)), true, at);
    t.add("Pose/Ambiguous", MetricType::Boolean, R, r.pose_ambiguous, true, at);
    t.add("Pose/Corners", MetricType::UInt8, R, u(r.corners), true, at);
    t.add("Pose/X mm", MetricType::Double, R, d(r.x_mm), true, at);
    t.add("Pose/Y mm", MetricType::Double, R, d(r.y_mm), true, at);
    t.add("Pose/Z mm", MetricType::Double, R, d(r.z_mm), true, at);
    t.add("Pose/Roll deg", MetricType::Double, R, d(r.roll_deg), true, at);
    t.add("Pose/Pitch deg", MetricType::Double, R, d(r.pitch_deg), true, at);
    t.add("Pose/Yaw deg", MetricType::Double, R, d(r.yaw_deg), true, at);
    t.add("Pose/SD X mm", MetricType::Double, R, d(r.sd_x_mm), true, at);
    t.add("Pose/SD Y mm", MetricType::Double, R, d(r.sd_y_mm), true, at);
    t.add("Pose/SD Z mm", MetricType::Double, R, d(r.sd_z_mm), true, at);
    t.add("Pose/SD Rx deg", MetricType::Double, R, d(r.sd_rx_deg), true, at);
    t.add("Pose/SD Ry deg", MetricType::Double, R, d(r.sd_ry_deg), true, at);
    t.add("Pose/SD Rz deg", MetricType::Double, R, d(r.sd_rz_deg), true, at);
    t.add("Pose/RMS px", MetricType::Double, R, d(r.rms_px), true, at);
    t.add("Docking/Valid", MetricType::Boolean, R, r.docking_valid, true, at);
    t.add("Docking/X mm", MetricType::Double, R, d(r.dock_x_mm), true, at);
    t.add("Docking/Y mm", MetricType::Double, R, d(r.dock_y_mm), true, at);
    t.add("Docking/Theta deg", MetricType::Double, R, d(r.dock_theta_deg), true, at);
    t.add("Docking/SD X mm", MetricType::Double, R, d(r.dock_sd_x_mm), true, at);
    t.add("Docking/SD Y mm", MetricType::Double, R, d(r.dock_sd_y_mm), true, at);
    t.add("Docking/SD Theta deg", MetricType::Double, R, d(r.dock_sd_theta_deg), true, at);
    // Health: the Modbus status word's bits, and the faults behind its fault bit.
    t.add("Status/Ready", MetricType::Boolean, S, st.ready);
    t.add("Status/Fault", MetricType::Boolean, S, st.fault);
    t.add("Status/Finished", MetricType::Boolean, S, st.finished);
    t.add("Status/Light on", MetricType::Boolean, S, st.light_on);
    t.add("Faults/Camera", MetricType::Boolean, S, st.camera_fault);
    t.add("Faults/Image degraded", MetricType::Boolean, S, st.image_degraded);
    t.add("Faults/Light", MetricType::Boolean, S, st.light_fault);
    t.add("Faults/Calibration mismatch", MetricType::Boolean, S, st.calibration_mismatch);
    t.add("Faults/Pose unavailable", MetricType::Boolean, S, st.pose_unavailable);
    // Counters and rates (registers 66-78).
    const protocol::ReaderCounters& c = st.counters;
    t.add("Counters/Results", MetricType::UInt64, C, u(std::uint64_t{c.reads} + c.no_reads));
    t.add("Counters/Reads", MetricType::UInt64, C, u(c.reads));
    t.add("Counters/No-reads", MetricType::UInt64, C, u(c.no_reads));
    t.add("Counters/Dropped", MetricType::UInt64, C, u(c.dropped_frames));
    t.add("Counters/Skipped", MetricType::UInt64, C, u(c.skipped_frames));
    t.add("Rates/Results per s", MetricType::Double, C, d(c.fps));
    t.add("Rates/Read ratio", MetricType::Double, C, d(st.read_ratio));
    t.add("Latency/p50 ms", MetricType::Double, C, d(c.latency_ms_p50));
    t.add("Latency/p99 ms", MetricType::Double, C, d(c.latency_ms_p99));
    return t.take();
}

std::vector<std::size_t> changedMetrics(const std::vector<Metric>& current, const std::vector<Metric>& sent,
                                        bool with_counters) {
    std::vector<std::size_t> out;
    const bool comparable = current.size() == sent.size();
    bool result_triggered = false;
    bool any_trigger = false;
    std::vector<std::size_t> followers; // non-triggering Result metrics that changed
    for (std::size_t k = 0; k < current.size(); ++k) {
        const Metric& m = current[k];
        if (m.group == MetricGroup::Constant) continue;
        if (m.group == MetricGroup::Counter && !with_counters) continue;
        if (comparable && sent[k].value == m.value) continue;
        if (!m.triggers) {
            followers.push_back(k);
            continue;
        }
        any_trigger = true;
        if (m.group == MetricGroup::Result) result_triggered = true;
        out.push_back(k);
    }
    if (!any_trigger) return {};
    if (result_triggered) out.insert(out.end(), followers.begin(), followers.end());
    return out;
}

std::string encodeNodeBirth(std::uint64_t bd_seq, const std::vector<Metric>& metrics, std::uint64_t seq,
                            std::uint64_t now_ms) {
    pb::Payload p;
    p.set_timestamp(now_ms);
    p.set_seq(seq);
    pb::Payload::Metric* bd = p.add_metrics();
    bd->set_name(std::string(kBdSeqMetric));
    bd->set_timestamp(now_ms);
    bd->set_datatype(static_cast<std::uint32_t>(MetricType::UInt64));
    bd->set_long_value(bd_seq);
    for (const Metric& m : metrics)
        addMetric(p, m, true, now_ms);
    return serialise(p);
}

std::string encodeDeviceBirth(const std::vector<Metric>& metrics, std::uint64_t seq, std::uint64_t now_ms) {
    pb::Payload p;
    p.set_timestamp(now_ms);
    p.set_seq(seq);
    for (const Metric& m : metrics)
        addMetric(p, m, true, now_ms);
    return serialise(p);
}

std::string encodeData(const std::vector<Metric>& metrics, const std::vector<std::size_t>& which, std::uint64_t seq,
                       std::uint64_t now_ms) {
    pb::Payload p;
    p.set_timestamp(now_ms);
    p.set_seq(seq);
    for (const std::size_t k : which)
        if (k < metrics.size()) addMetric(p, metrics[k], false, now_ms);
    return serialise(p);
}

std::string encodeNodeDeath(std::uint64_t bd_seq, std::uint64_t now_ms) {
    pb::Payload p;
    p.set_timestamp(now_ms);
    pb::Payload::Metric* bd = p.add_metrics();
    bd->set_name(std::string(kBdSeqMetric));
    bd->set_timestamp(now_ms);
    bd->set_datatype(static_cast<std::uint32_t>(MetricType::UInt64));
    bd->set_long_value(bd_seq);
    return serialise(p);
}

std::string encodeDeviceDeath(std::uint64_t seq, std::uint64_t now_ms) {
    pb::Payload p;
    p.set_timestamp(now_ms);
    p.set_seq(seq);
    return serialise(p);
}

Expected<NodeCommand> decodeNodeCommand(std::string_view payload) {
    if (payload.size() > kMaxCommandBytes)
        return invalidArgument("NCMD refused: " + std::to_string(payload.size()) + " bytes, more than " +
                               std::to_string(kMaxCommandBytes));
    try {
        pb::Payload p;
        // Parsing is bounded by the size above and by protobuf's own nesting limit (100).
        if (!p.ParseFromArray(payload.data(), static_cast<int>(payload.size())))
            return invalidArgument("NCMD refused: not a Sparkplug B payload");
        if (p.metrics_size() > kMaxCommandMetrics)
            return invalidArgument("NCMD refused: more than " + std::to_string(kMaxCommandMetrics) + " metrics");
        for (const pb::Payload::Metric& m : p.metrics()) {
            const bool rebirth = (m.has_name() && m.name() == kRebirthMetric) ||
                                 (!m.has_name() && m.has_alias() && m.alias() == kRebirthAlias);
            if (rebirth && m.value_case() == pb::Payload::Metric::kBooleanValue && m.boolean_value())
                return NodeCommand::Rebirth;
        }
        return NodeCommand::None;
    } catch (const std::bad_alloc&) { return invalidArgument("NCMD refused: out of memory while decoding it"); }
}

} // namespace fima::fleet
