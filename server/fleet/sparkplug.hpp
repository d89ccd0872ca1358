// Eclipse Sparkplug B 3.0 for the reader, as pure functions: the topic names, the metrics of the
// reader (the edge node) and of each camera (a device), the payloads of the birth, data and death
// certificates (protobuf, the schema in sparkplug_b.proto, encoded by libprotobuf's generated
// code), the message sequence number, and the one command the reader takes from the network:
// NCMD "Node Control/Rebirth". The publisher (fleet_publisher.hpp) decides when each goes out.
//
// Aliases: the node's metrics are 1..999, camera k's (k = 1..) k * 1000 + its position in the
// table; unique across the node and every device, as Sparkplug requires (§6.4.2), and the same in
// every birth of a run. Births carry every metric with name, alias, datatype and value; DDATA and
// NDATA carry only the metrics that changed, by alias alone (no name, no datatype, §6.4.5).
// Thread-safety: pure functions and value types; reentrant.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/common/expected.hpp"
#include "protocol/reader_result.hpp"
#include "server/fleet/reader_snapshot.hpp"

namespace fima::fleet {

inline constexpr std::string_view kSparkplugNamespace = "spBv1.0";
inline constexpr std::string_view kRebirthMetric = "Node Control/Rebirth";
inline constexpr std::string_view kBdSeqMetric = "bdSeq";
inline constexpr std::uint64_t kRebirthAlias = 1;
// An NCMD larger than this is refused unread (a rebirth command is a few dozen bytes).
inline constexpr std::size_t kMaxCommandBytes = std::size_t{64} * 1024;
// ... and one with more metrics than this.
inline constexpr int kMaxCommandMetrics = 256;

enum class MessageType { NBirth, NDeath, NData, NCmd, DBirth, DDeath, DData, DCmd };
[[nodiscard]] std::string_view messageTypeName(MessageType t); // "NBIRTH", ...

// spBv1.0/<group>/<NBIRTH|NDEATH|NDATA|NCMD>/<node>. The ids must have passed checkSparkplugId
// (server/fleet/mqtt_names.hpp) or come from sanitizeSparkplugId.
[[nodiscard]] std::string nodeTopic(std::string_view group, MessageType type, std::string_view node);
// spBv1.0/<group>/<DBIRTH|DDEATH|DDATA|DCMD>/<node>/<device>.
[[nodiscard]] std::string deviceTopic(std::string_view group, MessageType type, std::string_view node,
                                      std::string_view device);

// Sparkplug's DataType values used here (sparkplug_b.proto DataType).
enum class MetricType : std::uint32_t {
    Int32 = 3,
    UInt8 = 5,
    UInt32 = 7,
    UInt64 = 8,
    Double = 10,
    Boolean = 11,
    String = 12,
};

// When a metric goes out in a DATA message besides the births:
enum class MetricGroup : std::uint8_t {
    Result,   // the latest result's: on change, at most mqtt.max_rate_hz a camera
    Status,   // health and faults: on change (checked every status interval)
    Counter,  // counters, rates, uptime: when changed, at most every counters interval
    Constant, // fixed for the run (births only)
};

using MetricValue = std::variant<bool, std::int64_t, std::uint64_t, double, std::string>;

struct Metric {
    std::string_view name; // from a static table
    std::uint64_t alias = 0;
    MetricType type = MetricType::Boolean;
    MetricGroup group = MetricGroup::Constant;
    // A change of its value alone is no reason to send (the sequence and latency of a result:
    // they go along when something else changed).
    bool triggers = true;
    MetricValue value;
    std::uint64_t timestamp_ms = 0; // when the value was taken (a result's capture time); 0: now
};

// What the node's metrics say besides the snapshot: fixed for the run.
struct NodeInfo {
    std::string version; // the program's
    int cameras = 1;
};

// The latest result of a camera (server::readerResultFromFrame), and its state in words
// (server::frameStateName: "no_read", "read", "valid_pose"); none yet: state "no_read", zeros.
struct CameraResult {
    protocol::ReaderResult result;
    std::string state = "no_read";
};

// The node's metrics, every one, in alias order: Node Control/Rebirth (false), Properties/...,
// Status/... (bdSeq is not among them: encodeNodeBirth adds it).
[[nodiscard]] std::vector<Metric> nodeMetrics(const NodeInfo& info, const ReaderSnapshot& snapshot);
// Camera `camera`'s (its number, 1..) metrics, every one, in alias order. docs/fleet.md lists them.
[[nodiscard]] std::vector<Metric> cameraMetrics(int camera, const CameraSnapshot& status, const CameraResult& latest);

// Which of `current` to send, given what `sent` (the same table, as last sent) holds: those whose
// value differs, of the Result and Status groups, and of the Counter group only when
// `with_counters`; the non-triggering ones only along with a triggering change of their group. By
// index into `current`; empty when nothing is to go out. Tables of different sizes: all of
// `current` but the constants.
[[nodiscard]] std::vector<std::size_t> changedMetrics(const std::vector<Metric>& current,
                                                      const std::vector<Metric>& sent, bool with_counters);

// The message sequence number (§6.4.1): NBIRTH is 0, each later message of the node (DBIRTH,
// NDATA, DDATA, DDEATH) the next, 255 wrapping to 0. NDEATH carries none.
class SeqCounter {
  public:
    // The NBIRTH's: 0, and the next one 1.
    [[nodiscard]] std::uint64_t birth() {
        next_ = 1;
        return 0;
    }
    [[nodiscard]] std::uint64_t next() {
        const std::uint64_t s = next_;
        next_ = (next_ + 1) % 256;
        return s;
    }
    // The number the next message gets (next() then moves on: only once the message is sent).
    [[nodiscard]] std::uint64_t peek() const { return next_; }

  private:
    std::uint64_t next_ = 0;
};

// Payloads (serialised Sparkplug B Payload messages). `now_ms`: the message's timestamp, and that
// of each metric whose timestamp_ms is 0.
// NBIRTH: bdSeq (UInt64) first, then every node metric with name, alias, datatype and value.
[[nodiscard]] std::string encodeNodeBirth(std::uint64_t bd_seq, const std::vector<Metric>& metrics, std::uint64_t seq,
                                          std::uint64_t now_ms);
// DBIRTH: every metric with name, alias, datatype and value.
[[nodiscard]] std::string encodeDeviceBirth(const std::vector<Metric>& metrics, std::uint64_t seq,
                                            std::uint64_t now_ms);
// NDATA or DDATA: the metrics at `which` (indices into `metrics`), by alias and value alone.
[[nodiscard]] std::string encodeData(const std::vector<Metric>& metrics, const std::vector<std::size_t>& which,
                                     std::uint64_t seq, std::uint64_t now_ms);
// NDEATH (the last will, and the clean stop's): the bdSeq metric alone, no seq.
[[nodiscard]] std::string encodeNodeDeath(std::uint64_t bd_seq, std::uint64_t now_ms);
// DDEATH: no metric, a seq.
[[nodiscard]] std::string encodeDeviceDeath(std::uint64_t seq, std::uint64_t now_ms);

// What an NCMD asks of the reader.
enum class NodeCommand {
    None,    // a valid command the reader does not act on (a write to a metric it does not take)
    Rebirth, // "Node Control/Rebirth" (by name, or by its alias) = true: NBIRTH and DBIRTHs again
};
// `payload` (from the network) decoded: refused (InvalidArgument, no exception) when larger than
// kMaxCommandBytes, not a Sparkplug B payload, or holding more than kMaxCommandMetrics metrics.
[[nodiscard]] Expected<NodeCommand> decodeNodeCommand(std::string_view payload);

} // namespace fima::fleet
