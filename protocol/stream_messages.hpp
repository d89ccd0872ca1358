// The binary stream's messages (docs/protocol.md §3-§5): their payloads encoded and decoded.
// Decoding validates every field (lengths, ranges, finite numbers) and reads only the fields this
// version defines: bytes after them are a newer version's fields and are ignored.
// Thread-safety: value types and pure functions; reentrant.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/common/expected.hpp"
#include "protocol/reader_result.hpp"
#include "protocol/stream_frame.hpp"

namespace fima::protocol::stream {

inline constexpr std::size_t kMaxNameLength = 64;             // HELLO's software name, bytes
inline constexpr std::size_t kMaxResultPayload = 1024;        // RESULT's marker payload, bytes
inline constexpr std::size_t kMaxErrorMessage = 1024;         // ERROR's text, bytes
inline constexpr std::uint32_t kMaxMinIntervalMs = 3'600'000; // SUBSCRIBE: at most one result an hour
inline constexpr std::size_t kMaxCameraName = 32;             // version 2: a camera's name, bytes
inline constexpr std::size_t kMaxCameras = 32;                // version 2: cameras a HELLO lists (SUBSCRIBE's u32 mask)

// HELLO capability bits (the server's; a client sends 0). Unknown bits are ignored.
enum Capability : std::uint32_t {
    kCapResults = 1U << 0,   // serves RESULT after SUBSCRIBE
    kCapCounters = 1U << 1,  // RESULT can carry the reader counters (group kGroupCounters)
    kCapRateLimit = 1U << 2, // SUBSCRIBE's min_interval_ms is honoured
    kCapValidity = 1U << 3,  // RESULT can carry the validity group (kGroupValidity), HEARTBEAT the reader's state
    kCapTiming = 1U << 4,    // RESULT can carry the timing group (kGroupTiming), HEARTBEAT the clocks
    kCapCameras = 1U << 5,   // version 2: HELLO lists the cameras, SUBSCRIBE chooses, RESULT names its camera
};

// RESULT's optional groups, in the order they follow the fixed part; SUBSCRIBE asks for them.
enum Group : std::uint8_t {
    kGroupIdentity = 1U << 0, // sub-marker mask, ids, payload
    kGroupPose = 1U << 1,     // x y z roll pitch yaw
    kGroupDocking = 1U << 2,  // docking x y theta
    kGroupQuality = 1U << 3,  // RMS, latency
    kGroupCounters = 1U << 4, // the reader's counters
    kGroupValidity = 1U << 5, // why the pose is valid or not, corners used, standard deviations (later in version 1)
    kGroupTiming = 1U << 6,   // the reader's state, its clock's, the result's age when sent (later in version 1)
};
inline constexpr std::uint8_t kAllGroups = 0x7F; // every group this implementation knows

// RESULT's validity flags.
enum ResultFlag : std::uint16_t {
    kPatternSeen = 1U << 0,
    kPoseValid = 1U << 1,
    kDockingValid = 1U << 2,
    kPoseAmbiguous = 1U << 3,
};

struct Hello {
    std::uint8_t min_version = kMinVersion;
    std::uint8_t max_version = kVersion;
    std::uint32_t capabilities = 0;
    std::uint32_t idle_timeout_ms = 0;       // the sender closes a connection silent this long (0: never)
    std::uint32_t heartbeat_interval_ms = 0; // the sender sends HEARTBEAT after this long without sending (0: never)
    std::string name;                        // software and version, UTF-8, at most kMaxNameLength bytes
    // Version 2, the server's HELLO only: each camera's name, camera 1 first (encoded when not
    // empty; decodeServerHello reads it).
    std::vector<std::string> cameras = {};
    bool operator==(const Hello&) const = default;
};

struct Subscribe {
    std::uint32_t min_interval_ms = 0; // at most one RESULT per this interval (0: every result)
    std::uint32_t groups = kAllGroups; // Group bits wanted (bits this version does not define: ignored)
    // Version 2: bit k-1 asks for camera k; 0: every camera (then not encoded: an 8-byte SUBSCRIBE).
    std::uint32_t cameras = 0;
    bool operator==(const Subscribe&) const = default;
};

// RESULT's timing group: how current the result is, told by the reader itself.
struct ResultTiming {
    std::uint16_t reader_state = 0;       // ReaderState bits, as HEARTBEAT's
    ClockSync clock = ClockSync::Unknown; // the wall clock (capture_time_ms) synchronised?
    std::uint32_t age_ms = 0;             // capture to the moment this RESULT was sent (kAgeUnknown: unknown)
    MonotonicMs sent_mono_ms = 0;         // that moment on the reader's monotonic clock
    // Not on the wire: StreamClient's estimate of the age on arrival (age_ms plus the time the
    // frame spent in buffers and on the network beyond the session's quickest), or negative when
    // it has none. Docs/protocol.md "Staleness".
    double arrival_age_ms = -1;
    bool operator==(const ResultTiming& o) const {
        return reader_state == o.reader_state && clock == o.clock && age_ms == o.age_ms &&
               sent_mono_ms == o.sent_mono_ms;
    }
};

// Version 2: which camera a RESULT is of (after its groups).
struct ResultCamera {
    std::uint8_t number = 1; // 1..the HELLO's camera count
    std::string name;        // 1..kMaxCameraName bytes
    bool operator==(const ResultCamera&) const = default;
};

struct ResultMessage {
    ReaderResult result;                    // fields of groups not present keep their defaults
    std::optional<ReaderCounters> counters; // present with kGroupCounters
    std::optional<ResultTiming> timing;     // present with kGroupTiming
    std::uint8_t groups = 0;                // which groups this RESULT carries
    std::uint32_t dropped = 0; // results this subscriber lost (its queue was full) since the previous RESULT
    std::uint32_t skipped = 0; // results not sent because of min_interval_ms since the previous RESULT
    std::optional<ResultCamera> camera = std::nullopt; // version 2 (always there); none in version 1: camera 1
};

// HEARTBEAT's reader state bits (a server's, with kCapValidity; docs/protocol.md §4.4).
enum ReaderState : std::uint16_t {
    kStateReady = 1U << 0,         // the camera delivers frames: results are current
    kStateFault = 1U << 1,         // a fault (camera lost, store, light; the Modbus fault bit)
    kStateFinished = 1U << 2,      // a replay reached its end: no more results, on purpose
    kStateImageDegraded = 1U << 3, // the image is too dark or too noisy for valid poses
};

struct Heartbeat {
    std::uint64_t time_ms = 0;       // the sender's clock, ms since the Unix epoch (information only)
    std::uint64_t dropped_total = 0; // server: results this subscriber lost in all; client: 0
    // Appended later in version 1 (a trailing field): the server's reader state (ReaderState
    // bits); empty from a client or a server that does not send it.
    std::optional<std::uint16_t> reader_state = std::nullopt;
    // Appended after it (kCapTiming): the wall clock's state and the send time on the reader's
    // monotonic clock; sent only with reader_state.
    std::optional<ClockSync> clock = std::nullopt;
    std::optional<MonotonicMs> sent_mono_ms = std::nullopt;
    // Version 2, the server's, after sent_mono_ms: each camera's reader state, camera 1 first
    // (reader_state is camera 1's); sent only with the clocks.
    std::vector<std::uint16_t> camera_states = {};
    bool operator==(const Heartbeat&) const = default;
};

// ERROR codes (docs/protocol.md §6). Receivers show codes they do not know as numbers.
enum class ErrorCode : std::uint16_t {
    MalformedFrame = 1, // bad magic, version 0, non-zero flags, or a payload that does not parse
    BadCrc = 2,
    FrameTooLarge = 3,
    UnknownMessageType = 4, // a core type this version does not define
    UnsupportedVersion = 5, // no common version, or a frame of another version than the session's
    UnexpectedMessage = 6,  // a valid message at the wrong time or in the wrong direction
    SequenceError = 7,
    InvalidRequest = 8, // SUBSCRIBE values out of range
    Timeout = 9,        // nothing received for the idle timeout
    TooManyConnections = 10,
    ShuttingDown = 11,
};
[[nodiscard]] std::string_view errorCodeName(std::uint16_t code);
[[nodiscard]] ErrorCode errorCodeFor(DecodeError e);

struct ErrorMessage {
    std::uint16_t code = 0; // an ErrorCode (or a newer one)
    std::string message;    // UTF-8, at most kMaxErrorMessage bytes
    bool operator==(const ErrorMessage&) const = default;
};

// Payload encoders. Strings go through sanitizeUtf8 with their limit;
// non-finite numbers are sent as 0 with their validity flag cleared.
[[nodiscard]] std::vector<std::uint8_t> encodePayload(const Hello& m);
[[nodiscard]] std::vector<std::uint8_t> encodePayload(const Subscribe& m);
[[nodiscard]] std::vector<std::uint8_t> encodePayload(const ResultMessage& m);
[[nodiscard]] std::vector<std::uint8_t> encodePayload(const Heartbeat& m);
[[nodiscard]] std::vector<std::uint8_t> encodePayload(const ErrorMessage& m);

// Payload decoders: the message, or an error saying which field is wrong (answer it with ERROR
// MalformedFrame, or InvalidRequest for SUBSCRIBE's values).
// decodeHello reads the fields every HELLO has (a client's, or a server's before the version is
// known) and ignores the rest; decodeServerHello also the camera list a server's HELLO of
// `version` 2 or more must carry.
[[nodiscard]] Expected<Hello> decodeHello(std::span<const std::uint8_t> payload);
[[nodiscard]] Expected<Hello> decodeServerHello(std::span<const std::uint8_t> payload, std::uint8_t version);
// `version`: the session's; a version 1 decoder ignores what follows its fields, as version 1 did.
[[nodiscard]] Expected<Subscribe> decodeSubscribe(std::span<const std::uint8_t> payload,
                                                  std::uint8_t version = kMinVersion);
// `version`: the session's (a version 2 RESULT carries its camera after the groups).
[[nodiscard]] Expected<ResultMessage> decodeResult(std::span<const std::uint8_t> payload,
                                                   std::uint8_t version = kMinVersion);
[[nodiscard]] Expected<Heartbeat> decodeHeartbeat(std::span<const std::uint8_t> payload,
                                                  std::uint8_t version = kMinVersion);
[[nodiscard]] Expected<ErrorMessage> decodeError(std::span<const std::uint8_t> payload);

// An extension frame (type 0x80-0xFF): skipped by this version.
struct Extension {
    std::uint8_t type = 0;
};
using Message = std::variant<Hello, Subscribe, ResultMessage, Heartbeat, ErrorMessage, Extension>;

// The message of a frame from FrameDecoder (its type is a core or extension type), decoded for the
// version in its header. A HELLO is decoded as decodeHello does (its camera list is not read).
[[nodiscard]] Expected<Message> decodeMessage(const Frame& frame);

// The version two HELLOs agree on: the highest both speak, or nothing when their ranges do not meet.
[[nodiscard]] std::optional<std::uint8_t> negotiateVersion(const Hello& a, const Hello& b);

// `s` as valid UTF-8 of at most `max` bytes: invalid bytes become '?', a character that would
// cross `max` is left out whole.
[[nodiscard]] std::string sanitizeUtf8(std::string_view s, std::size_t max);
[[nodiscard]] bool isValidUtf8(std::string_view s);

} // namespace fima::protocol::stream
