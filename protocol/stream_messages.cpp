#include "protocol/stream_messages.hpp"

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>

#include "protocol/stream_bytes.hpp"

namespace fima::protocol::stream {
namespace {

// Length of the UTF-8 sequence starting at s[i], or 0 when it is not valid there (overlong forms,
// surrogates and code points above U+10FFFF included).
std::size_t utf8SequenceLength(std::string_view s, std::size_t i) {
    const auto b0 = static_cast<unsigned char>(s[i]);
    if (b0 < 0x80) return 1;
    std::size_t n = 0;
    std::uint32_t cp = 0;
    if ((b0 & 0xE0U) == 0xC0U) {
        n = 2;
        cp = b0 & 0x1FU;
    } else if ((b0 & 0xF0U) == 0xE0U) {
        n = 3;
        cp = b0 & 0x0FU;
    } else if ((b0 & 0xF8U) == 0xF0U) {
        n = 4;
        cp = b0 & 0x07U;
    } else {
        return 0;
    }
    if (s.size() - i < n) return 0;
    for (std::size_t k = 1; k < n; ++k) {
        const auto b = static_cast<unsigned char>(s[i + k]);
        if ((b & 0xC0U) != 0x80U) return 0;
        cp = (cp << 6) | (b & 0x3FU);
    }
    static constexpr std::uint32_t kMinForLength[5] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMinForLength[n] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return 0;
    return n;
}

Error malformed(std::string_view message, std::string_view what) {
    return invalidArgument(std::string(message) + ": " + std::string(what));
}

void putString8(ByteWriter& w, const std::string& s) {
    w.u8(static_cast<std::uint8_t>(s.size()));
    w.bytes(s);
}

void putString16(ByteWriter& w, const std::string& s) {
    w.u16(static_cast<std::uint16_t>(s.size()));
    w.bytes(s);
}

// A length-prefixed UTF-8 string of at most `max` bytes.
bool getString(ByteReader& r, std::size_t length, std::size_t max, std::string& out) {
    return length <= max && r.bytes(length, out) && isValidUtf8(out);
}

double finiteOr0(double v) { return std::isfinite(v) ? v : 0.0; }

// A camera's name: 1..kMaxCameraName bytes of letters, digits, '_' and '-' (server/camera/camera_list.hpp).
bool validCameraName(std::string_view s) {
    if (s.empty() || s.size() > kMaxCameraName) return false;
    return std::all_of(s.begin(), s.end(), [](char c) {
        return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
    });
}

// What goes on the wire for a name: invalid bytes as '_', cut to the limit, never empty.
std::string wireCameraName(std::string_view s) {
    std::string out;
    for (char c : s.substr(0, kMaxCameraName))
        out.push_back(validCameraName(std::string_view(&c, 1)) ? c : '_');
    return out.empty() ? std::string("camera") : out;
}

bool allFinite(std::initializer_list<double> values) {
    for (double v : values)
        if (!std::isfinite(v)) return false;
    return true;
}

} // namespace

std::string sanitizeUtf8(std::string_view s, std::size_t max) {
    std::string out;
    out.reserve(std::min(s.size(), max));
    for (std::size_t i = 0; i < s.size();) {
        const std::size_t n = utf8SequenceLength(s, i);
        const std::size_t len = n == 0 ? 1 : n;
        if (out.size() + len > max) break;
        if (n == 0)
            out.push_back('?');
        else
            out.append(s.substr(i, n));
        i += len;
    }
    return out;
}

bool isValidUtf8(std::string_view s) {
    for (std::size_t i = 0; i < s.size();) {
        const std::size_t n = utf8SequenceLength(s, i);
        if (n == 0) return false;
        i += n;
    }
    return true;
}

std::string_view errorCodeName(std::uint16_t code) {
    switch (static_cast<ErrorCode>(code)) {
    case ErrorCode::MalformedFrame:
        return "malformed frame";
    case ErrorCode::BadCrc:
        return "bad CRC";
    case ErrorCode::FrameTooLarge:
        return "frame too large";
    case ErrorCode::UnknownMessageType:
        return "unknown message type";
    case ErrorCode::UnsupportedVersion:
        return "unsupported version";
    case ErrorCode::UnexpectedMessage:
        return "unexpected message";
    case ErrorCode::SequenceError:
        return "sequence error";
    case ErrorCode::InvalidRequest:
        return "invalid request";
    case ErrorCode::Timeout:
        return "timeout";
    case ErrorCode::TooManyConnections:
        return "too many connections";
    case ErrorCode::ShuttingDown:
        return "shutting down";
    }
    return "unknown error code";
}

ErrorCode errorCodeFor(DecodeError e) {
    switch (e) {
    case DecodeError::BadMagic:
    case DecodeError::BadVersion:
    case DecodeError::BadFlags:
        return ErrorCode::MalformedFrame;
    case DecodeError::FrameTooLarge:
        return ErrorCode::FrameTooLarge;
    case DecodeError::BadCrc:
        return ErrorCode::BadCrc;
    case DecodeError::UnknownType:
        return ErrorCode::UnknownMessageType;
    case DecodeError::SequenceGap:
        return ErrorCode::SequenceError;
    }
    return ErrorCode::MalformedFrame;
}

// HELLO: min_version u8, max_version u8, capabilities u32, idle_timeout_ms u32,
// heartbeat_interval_ms u32, name length u8, name.
std::vector<std::uint8_t> encodePayload(const Hello& m) {
    std::vector<std::uint8_t> out;
    ByteWriter w(out);
    w.u8(m.min_version);
    w.u8(m.max_version);
    w.u32(m.capabilities);
    w.u32(m.idle_timeout_ms);
    w.u32(m.heartbeat_interval_ms);
    putString8(w, sanitizeUtf8(m.name, kMaxNameLength));
    if (!m.cameras.empty()) { // version 2, the server's: the camera list
        const std::size_t n = std::min(m.cameras.size(), kMaxCameras);
        w.u8(static_cast<std::uint8_t>(n));
        for (std::size_t k = 0; k < n; ++k)
            putString8(w, wireCameraName(m.cameras[k]));
    }
    return out;
}

namespace {
Expected<Hello> decodeHelloFields(ByteReader& r) {
    Hello m;
    std::uint8_t name_length = 0;
    if (!r.u8(m.min_version) || !r.u8(m.max_version) || !r.u32(m.capabilities) || !r.u32(m.idle_timeout_ms) ||
        !r.u32(m.heartbeat_interval_ms) || !r.u8(name_length))
        return malformed("HELLO", "payload shorter than its fields");
    if (m.min_version == 0 || m.max_version < m.min_version)
        return malformed("HELLO", "version range " + std::to_string(m.min_version) + "-" +
                                      std::to_string(m.max_version) + " is not valid");
    if (!getString(r, name_length, kMaxNameLength, m.name))
        return malformed("HELLO", "name longer than its payload, than 64 bytes, or not UTF-8");
    return m;
}
} // namespace

Expected<Hello> decodeHello(std::span<const std::uint8_t> payload) {
    ByteReader r(payload);
    return decodeHelloFields(r); // what follows the name is a newer version's (or a server's camera list)
}

Expected<Hello> decodeServerHello(std::span<const std::uint8_t> payload, std::uint8_t version) {
    ByteReader r(payload);
    auto m = decodeHelloFields(r);
    if (!m || version < 2) return m;
    std::uint8_t count = 0;
    if (!r.u8(count)) return malformed("HELLO", "a version 2 server's HELLO without its camera list");
    if (count == 0 || count > kMaxCameras) return malformed("HELLO", std::to_string(count) + " cameras: 1 to 32");
    for (std::uint8_t k = 0; k < count; ++k) {
        std::uint8_t length = 0;
        std::string name;
        if (!r.u8(length) || !getString(r, length, kMaxCameraName, name) || !validCameraName(name))
            return malformed("HELLO", "camera " + std::to_string(k + 1) +
                                          "'s name cut short, longer than 32 bytes, or not letters, digits, _ and -");
        m->cameras.push_back(std::move(name));
    }
    return m;
}

// SUBSCRIBE: min_interval_ms u32, groups u32.
std::vector<std::uint8_t> encodePayload(const Subscribe& m) {
    std::vector<std::uint8_t> out;
    ByteWriter w(out);
    w.u32(m.min_interval_ms);
    w.u32(m.groups);
    if (m.cameras != 0) w.u32(m.cameras); // version 2; absent: every camera
    return out;
}

Expected<Subscribe> decodeSubscribe(std::span<const std::uint8_t> payload, std::uint8_t version) {
    ByteReader r(payload);
    Subscribe m;
    if (!r.u32(m.min_interval_ms) || !r.u32(m.groups)) return malformed("SUBSCRIBE", "payload shorter than its fields");
    if (m.min_interval_ms > kMaxMinIntervalMs)
        return malformed("SUBSCRIBE", "min_interval_ms " + std::to_string(m.min_interval_ms) + " above 3600000");
    if (version >= 2 && r.remaining() > 0 && !r.u32(m.cameras))
        return malformed("SUBSCRIBE", "cameras field cut short");
    return m;
}

// RESULT: the fixed part (28 bytes), then the groups present, in bit order.
std::vector<std::uint8_t> encodePayload(const ResultMessage& m) {
    const ReaderResult& res = m.result;
    const std::uint8_t groups =
        m.groups & kAllGroups & (m.counters ? 0xFFU : ~kGroupCounters) & (m.timing ? 0xFFU : ~kGroupTiming);
    const bool pose_finite = allFinite({res.x_mm, res.y_mm, res.z_mm, res.roll_deg, res.pitch_deg, res.yaw_deg});
    const bool dock_finite = allFinite({res.dock_x_mm, res.dock_y_mm, res.dock_theta_deg});
    std::uint16_t flags = 0;
    if (res.pattern_seen) flags |= kPatternSeen;
    if (res.pose_valid && pose_finite) flags |= kPoseValid;
    if (res.docking_valid && pose_finite && dock_finite) flags |= kDockingValid;
    if (res.pose_ambiguous && pose_finite) flags |= kPoseAmbiguous;

    std::vector<std::uint8_t> out;
    ByteWriter w(out);
    w.u32(res.sequence);
    w.u64(res.capture_time_ms);
    w.u32(res.frame_number);
    w.u16(flags);
    w.u8(static_cast<std::uint8_t>(res.read_by));
    w.u8(groups);
    w.u32(m.dropped);
    w.u32(m.skipped);
    if ((groups & kGroupIdentity) != 0) {
        w.u8(res.submarker_mask & 0x0FU);
        w.i32(std::max(res.id_top_right, -1));
        w.i32(std::max(res.id_bottom_left, -1));
        putString16(w, sanitizeUtf8(res.payload, kMaxResultPayload));
    }
    if ((groups & kGroupPose) != 0) {
        for (double v : {res.x_mm, res.y_mm, res.z_mm, res.roll_deg, res.pitch_deg, res.yaw_deg})
            w.f64(pose_finite ? v : 0.0);
    }
    if ((groups & kGroupDocking) != 0) {
        for (double v : {res.dock_x_mm, res.dock_y_mm, res.dock_theta_deg})
            w.f64(dock_finite ? v : 0.0);
    }
    if ((groups & kGroupQuality) != 0) {
        w.f64(finiteOr0(res.rms_px));
        w.f64(finiteOr0(res.latency_ms));
    }
    if ((groups & kGroupCounters) != 0) {
        const ReaderCounters& c = *m.counters;
        w.u32(c.reads);
        w.u32(c.no_reads);
        w.u32(c.dropped_frames);
        w.u32(c.uptime_s);
        w.f64(finiteOr0(c.fps));
        w.f64(finiteOr0(c.latency_ms_p50));
        w.f64(finiteOr0(c.latency_ms_p99));
        w.u32(c.skipped_frames); // appended to the group (docs/protocol.md §4.3): after the first 40 bytes
    }
    if ((groups & kGroupValidity) != 0) {
        w.u8(res.pose_status);
        w.u8(res.corners);
        for (double v : {res.sd_x_mm, res.sd_y_mm, res.sd_z_mm, res.sd_rx_deg, res.sd_ry_deg, res.sd_rz_deg,
                         res.dock_sd_x_mm, res.dock_sd_y_mm, res.dock_sd_theta_deg, res.image_white, res.image_noise})
            w.f64(std::isfinite(v) && v >= 0 ? v : 0.0);
    }
    if ((groups & kGroupTiming) != 0) {
        const ResultTiming& t = *m.timing;
        w.u16(t.reader_state);
        w.u8(static_cast<std::uint8_t>(t.clock));
        w.u32(t.age_ms);
        w.u64(t.sent_mono_ms);
    }
    if (m.camera) { // version 2: after the groups
        w.u8(m.camera->number);
        putString8(w, wireCameraName(m.camera->name));
    }
    return out;
}

Expected<ResultMessage> decodeResult(std::span<const std::uint8_t> payload, std::uint8_t version) {
    ByteReader r(payload);
    ResultMessage m;
    ReaderResult& res = m.result;
    std::uint16_t flags = 0;
    std::uint8_t read_by = 0;
    if (!r.u32(res.sequence) || !r.u64(res.capture_time_ms) || !r.u32(res.frame_number) || !r.u16(flags) ||
        !r.u8(read_by) || !r.u8(m.groups) || !r.u32(m.dropped) || !r.u32(m.skipped))
        return malformed("RESULT", "payload shorter than its fixed fields");
    res.pattern_seen = (flags & kPatternSeen) != 0;
    res.pose_valid = (flags & kPoseValid) != 0;
    res.docking_valid = (flags & kDockingValid) != 0;
    res.pose_ambiguous = (flags & kPoseAmbiguous) != 0;
    res.read_by = static_cast<ReadBy>(read_by); // values above 5 are a newer version's reading paths
    if ((m.groups & kGroupIdentity) != 0) {
        std::uint16_t length = 0;
        if (!r.u8(res.submarker_mask) || !r.i32(res.id_top_right) || !r.i32(res.id_bottom_left) || !r.u16(length))
            return malformed("RESULT", "identity group cut short");
        if (res.submarker_mask > 0x0F) return malformed("RESULT", "sub-marker mask has bits above 3");
        if (res.id_top_right < -1 || res.id_bottom_left < -1) return malformed("RESULT", "id below -1");
        if (!getString(r, length, kMaxResultPayload, res.payload))
            return malformed("RESULT", "payload longer than its frame, than 1024 bytes, or not UTF-8");
    }
    if ((m.groups & kGroupPose) != 0) {
        if (!r.f64(res.x_mm) || !r.f64(res.y_mm) || !r.f64(res.z_mm) || !r.f64(res.roll_deg) || !r.f64(res.pitch_deg) ||
            !r.f64(res.yaw_deg))
            return malformed("RESULT", "pose group cut short");
        if (!allFinite({res.x_mm, res.y_mm, res.z_mm, res.roll_deg, res.pitch_deg, res.yaw_deg}))
            return malformed("RESULT", "pose not finite");
    }
    if ((m.groups & kGroupDocking) != 0) {
        if (!r.f64(res.dock_x_mm) || !r.f64(res.dock_y_mm) || !r.f64(res.dock_theta_deg))
            return malformed("RESULT", "docking group cut short");
        if (!allFinite({res.dock_x_mm, res.dock_y_mm, res.dock_theta_deg}))
            return malformed("RESULT", "docking not finite");
    }
    if ((m.groups & kGroupQuality) != 0) {
        if (!r.f64(res.rms_px) || !r.f64(res.latency_ms)) return malformed("RESULT", "quality group cut short");
        if (!allFinite({res.rms_px, res.latency_ms})) return malformed("RESULT", "quality not finite");
    }
    if ((m.groups & kGroupCounters) != 0) {
        ReaderCounters c;
        if (!r.u32(c.reads) || !r.u32(c.no_reads) || !r.u32(c.dropped_frames) || !r.u32(c.uptime_s) || !r.f64(c.fps) ||
            !r.f64(c.latency_ms_p50) || !r.f64(c.latency_ms_p99))
            return malformed("RESULT", "counters group cut short");
        if (!allFinite({c.fps, c.latency_ms_p50, c.latency_ms_p99})) return malformed("RESULT", "counters not finite");
        // skipped_frames came later: a 40-byte group at the end (an earlier reader's) leaves it 0;
        // in version 2 the group is always whole (the camera fields follow it).
        if ((version >= 2 || r.remaining() > 0) && !r.u32(c.skipped_frames))
            return malformed("RESULT", "counters group cut short");
        m.counters = c;
    }
    if ((m.groups & kGroupValidity) != 0) {
        if (!r.u8(res.pose_status) || !r.u8(res.corners) || !r.f64(res.sd_x_mm) || !r.f64(res.sd_y_mm) ||
            !r.f64(res.sd_z_mm) || !r.f64(res.sd_rx_deg) || !r.f64(res.sd_ry_deg) || !r.f64(res.sd_rz_deg) ||
            !r.f64(res.dock_sd_x_mm) || !r.f64(res.dock_sd_y_mm) || !r.f64(res.dock_sd_theta_deg) ||
            !r.f64(res.image_white) || !r.f64(res.image_noise))
            return malformed("RESULT", "validity group cut short");
        for (double v : {res.sd_x_mm, res.sd_y_mm, res.sd_z_mm, res.sd_rx_deg, res.sd_ry_deg, res.sd_rz_deg,
                         res.dock_sd_x_mm, res.dock_sd_y_mm, res.dock_sd_theta_deg, res.image_white, res.image_noise}) {
            if (!std::isfinite(v) || v < 0) return malformed("RESULT", "validity value not finite or negative");
        }
    } else {
        res.pose_status = kPoseStatusNone; // not sent: unknown
    }
    if ((m.groups & kGroupTiming) != 0) {
        ResultTiming t;
        std::uint8_t clock = 0;
        if (!r.u16(t.reader_state) || !r.u8(clock) || !r.u32(t.age_ms) || !r.u64(t.sent_mono_ms))
            return malformed("RESULT", "timing group cut short");
        t.clock = clock <= 2 ? static_cast<ClockSync>(clock) : ClockSync::Unknown; // a newer state: unknown
        m.timing = t;
    }
    if (version >= 2) {
        ResultCamera camera;
        std::uint8_t length = 0;
        if (!r.u8(camera.number) || !r.u8(length)) return malformed("RESULT", "version 2 camera fields missing");
        if (camera.number == 0) return malformed("RESULT", "camera 0");
        if (!getString(r, length, kMaxCameraName, camera.name) || !validCameraName(camera.name))
            return malformed("RESULT", "camera name cut short, longer than 32 bytes, or not letters, digits, _ and -");
        m.camera = std::move(camera);
    }
    // Group bits above kAllGroups belong to a newer version: their bytes follow and are ignored.
    return m;
}

// HEARTBEAT: time_ms u64, dropped_total u64.
std::vector<std::uint8_t> encodePayload(const Heartbeat& m) {
    std::vector<std::uint8_t> out;
    ByteWriter w(out);
    w.u64(m.time_ms);
    w.u64(m.dropped_total);
    if (m.reader_state) {
        w.u16(*m.reader_state);
        if (m.clock && m.sent_mono_ms) {
            w.u8(static_cast<std::uint8_t>(*m.clock));
            w.u64(*m.sent_mono_ms);
            if (!m.camera_states.empty()) { // version 2, the server's
                const std::size_t n = std::min(m.camera_states.size(), kMaxCameras);
                w.u8(static_cast<std::uint8_t>(n));
                for (std::size_t k = 0; k < n; ++k)
                    w.u16(m.camera_states[k]);
            }
        }
    }
    return out;
}

Expected<Heartbeat> decodeHeartbeat(std::span<const std::uint8_t> payload, std::uint8_t version) {
    ByteReader r(payload);
    Heartbeat m;
    if (!r.u64(m.time_ms) || !r.u64(m.dropped_total)) return malformed("HEARTBEAT", "payload shorter than its fields");
    if (r.remaining() >= 2) { // the reader state, appended later in version 1
        std::uint16_t state = 0;
        (void)r.u16(state);
        m.reader_state = state;
        std::uint8_t clock = 0;
        MonotonicMs sent = 0;
        if (r.remaining() >= 9 && r.u8(clock) && r.u64(sent)) { // the clocks, appended after it
            m.clock = clock <= 2 ? static_cast<ClockSync>(clock) : ClockSync::Unknown;
            m.sent_mono_ms = sent;
            std::uint8_t count = 0;
            if (version >= 2 && r.remaining() > 0 && r.u8(count)) { // version 2: each camera's state
                if (count == 0 || count > kMaxCameras)
                    return malformed("HEARTBEAT", std::to_string(count) + " camera states: 1 to 32");
                for (std::uint8_t k = 0; k < count; ++k) {
                    std::uint16_t st = 0;
                    if (!r.u16(st)) return malformed("HEARTBEAT", "camera states cut short");
                    m.camera_states.push_back(st);
                }
            }
        }
    }
    return m;
}

// ERROR: code u16, message length u16, message.
std::vector<std::uint8_t> encodePayload(const ErrorMessage& m) {
    std::vector<std::uint8_t> out;
    ByteWriter w(out);
    w.u16(m.code);
    putString16(w, sanitizeUtf8(m.message, kMaxErrorMessage));
    return out;
}

Expected<ErrorMessage> decodeError(std::span<const std::uint8_t> payload) {
    ByteReader r(payload);
    ErrorMessage m;
    std::uint16_t length = 0;
    if (!r.u16(m.code) || !r.u16(length)) return malformed("ERROR", "payload shorter than its fields");
    if (!getString(r, length, kMaxErrorMessage, m.message))
        return malformed("ERROR", "message longer than its frame, than 1024 bytes, or not UTF-8");
    return m;
}

namespace {
template <typename T>
Expected<Message> widen(Expected<T> e) {
    if (!e) return e.error();
    return Message(std::move(e).value());
}
} // namespace

Expected<Message> decodeMessage(const Frame& frame) {
    switch (frame.type) {
    case static_cast<std::uint8_t>(MessageType::Hello):
        return widen(decodeHello(frame.payload));
    case static_cast<std::uint8_t>(MessageType::Subscribe):
        return widen(decodeSubscribe(frame.payload, frame.version));
    case static_cast<std::uint8_t>(MessageType::Result):
        return widen(decodeResult(frame.payload, frame.version));
    case static_cast<std::uint8_t>(MessageType::Heartbeat):
        return widen(decodeHeartbeat(frame.payload, frame.version));
    case static_cast<std::uint8_t>(MessageType::Error):
        return widen(decodeError(frame.payload));
    default:
        break;
    }
    if (isExtensionType(frame.type)) return Message(Extension{frame.type});
    return invalidArgument("unknown message type " + std::to_string(frame.type));
}

std::optional<std::uint8_t> negotiateVersion(const Hello& a, const Hello& b) {
    const std::uint8_t high = std::min(a.max_version, b.max_version);
    const std::uint8_t low = std::max(a.min_version, b.min_version);
    if (high < low || high == 0) return std::nullopt;
    return high;
}

} // namespace fima::protocol::stream
