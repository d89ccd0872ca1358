#include "protocol/modbus_map.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

namespace fima::protocol::modbus {
namespace {

void put32(ResultImage& img, std::uint16_t at, std::uint32_t v) {
    img[at] = static_cast<std::uint16_t>(v >> 16);
    img[at + 1] = static_cast<std::uint16_t>(v & 0xFFFFU);
}

void put64(ResultImage& img, std::uint16_t at, std::uint64_t v) {
    for (int i = 0; i < 4; ++i)
        img[at + i] = static_cast<std::uint16_t>((v >> (16 * (3 - i))) & 0xFFFFU);
}

// Scaled to an integer, rounded, saturated; NaN gives 0.
std::int32_t scaled32(double v, double scale) {
    if (!std::isfinite(v))
        return v > 0 ? std::numeric_limits<std::int32_t>::max()
                     : (v < 0 ? std::numeric_limits<std::int32_t>::min() : 0);
    const double s = std::round(v * scale);
    return static_cast<std::int32_t>(std::clamp(s, static_cast<double>(std::numeric_limits<std::int32_t>::min()),
                                                static_cast<double>(std::numeric_limits<std::int32_t>::max())));
}

std::uint16_t scaledU16(double v, double scale) {
    if (!std::isfinite(v) || v < 0) return v > 0 ? 0xFFFFU : 0;
    return static_cast<std::uint16_t>(std::min(std::round(v * scale), 65535.0));
}

std::uint16_t id16(std::int32_t id) {
    return id < 0 || id > 0xFFFE ? std::uint16_t{0xFFFFU} : static_cast<std::uint16_t>(id);
}

std::uint32_t get32(std::span<const std::uint16_t, kResultRegisters> r, std::uint16_t at) {
    return (static_cast<std::uint32_t>(r[at]) << 16) | r[at + 1];
}

std::uint16_t be16(std::span<const std::uint8_t> b, std::size_t at) {
    return static_cast<std::uint16_t>((b[at] << 8) | b[at + 1]);
}

bool within(std::uint32_t address, std::uint32_t count, std::uint32_t begin, std::uint32_t end) {
    return address >= begin && address + count <= end;
}

} // namespace

ResultImage encode(const ReaderResult& r, const ReaderCounters& c, const ServerFlags& f) {
    ResultImage img{};
    std::uint16_t status = 0;
    if (f.ready) status |= kReady;
    if (r.pattern_seen) status |= kPatternSeen;
    if (r.pose_valid) status |= kPoseValid;
    if (f.result_available) status |= kResultAvailable;
    if (f.overrun) status |= kOverrun;
    if (f.fault) status |= kFault;
    if (r.docking_valid && r.pose_valid) status |= kDockingValid;
    if (f.light_on) status |= kLightOn;
    if (r.pattern_seen && r.payload.size() > kPayloadBytes) status |= kPayloadTruncated;
    if (r.pose_valid && r.pose_ambiguous) status |= kPoseAmbiguous;
    if (f.finished) status |= kFinished;
    if (f.image_degraded) status |= kImageDegraded;
    img[kStatus] = status;
    img[kMapVersionReg] = kMapVersion;
    put32(img, kSequence, r.sequence);
    put64(img, kCaptureTime, r.capture_time_ms);
    put32(img, kFrameNumber, r.frame_number);
    if (r.pose_valid) {
        put32(img, kPoseX, static_cast<std::uint32_t>(scaled32(r.x_mm, 100)));
        put32(img, kPoseY, static_cast<std::uint32_t>(scaled32(r.y_mm, 100)));
        put32(img, kPoseZ, static_cast<std::uint32_t>(scaled32(r.z_mm, 100)));
        put32(img, kRoll, static_cast<std::uint32_t>(scaled32(r.roll_deg, 1000)));
        put32(img, kPitch, static_cast<std::uint32_t>(scaled32(r.pitch_deg, 1000)));
        put32(img, kYaw, static_cast<std::uint32_t>(scaled32(r.yaw_deg, 1000)));
        img[kRms] = scaledU16(r.rms_px, 1000);
        if (r.docking_valid) {
            put32(img, kDockX, static_cast<std::uint32_t>(scaled32(r.dock_x_mm, 100)));
            put32(img, kDockY, static_cast<std::uint32_t>(scaled32(r.dock_y_mm, 100)));
            put32(img, kDockTheta, static_cast<std::uint32_t>(scaled32(r.dock_theta_deg, 1000)));
        }
    }
    img[kIdTopRight] = 0xFFFFU;
    img[kIdBottomLeft] = 0xFFFFU;
    if (r.pattern_seen) {
        img[kSubmarkerMask] = r.submarker_mask & 0x0FU;
        img[kIdTopRight] = id16(r.id_top_right);
        img[kIdBottomLeft] = id16(r.id_bottom_left);
        img[kReadBy] = static_cast<std::uint16_t>(r.read_by);
        img[kPayloadLength] = static_cast<std::uint16_t>(std::min<std::size_t>(r.payload.size(), 0xFFFFU));
        const std::size_t n = std::min<std::size_t>(r.payload.size(), kPayloadBytes);
        for (std::size_t i = 0; i < n; ++i) {
            const auto byte = static_cast<std::uint8_t>(r.payload[i]);
            auto& reg = img[kPayload + i / 2];
            reg = static_cast<std::uint16_t>(i % 2 == 0 ? (reg | (byte << 8)) : (reg | byte));
        }
    }
    put32(img, kReads, c.reads);
    put32(img, kNoReads, c.no_reads);
    put32(img, kDroppedFrames, c.dropped_frames);
    img[kFps] = scaledU16(c.fps, 10);
    img[kLatencyP50] = scaledU16(c.latency_ms_p50, 10);
    img[kLatencyP99] = scaledU16(c.latency_ms_p99, 10);
    put32(img, kUptime, c.uptime_s);
    put32(img, kSkippedFrames, c.skipped_frames);
    img[kPoseStatus] = r.pose_status;
    img[kCorners] = r.corners;
    img[kSdX] = scaledU16(r.sd_x_mm, 100);
    img[kSdX + 1] = scaledU16(r.sd_y_mm, 100);
    img[kSdX + 2] = scaledU16(r.sd_z_mm, 100);
    img[kSdRx] = scaledU16(r.sd_rx_deg, 1000);
    img[kSdRx + 1] = scaledU16(r.sd_ry_deg, 1000);
    img[kSdRx + 2] = scaledU16(r.sd_rz_deg, 1000);
    img[kDockSdX] = scaledU16(r.dock_sd_x_mm, 100);
    img[kDockSdX + 1] = scaledU16(r.dock_sd_y_mm, 100);
    img[kDockSdTheta] = scaledU16(r.dock_sd_theta_deg, 1000);
    img[kImageWhite] = scaledU16(r.image_white, 1);
    img[kImageNoise] = scaledU16(r.image_noise, 100);
    return img;
}

void stampRead(ResultImage& img, MonotonicMs now_mono_ms, MonotonicMs capture_mono_ms, ClockSync clock) {
    put32(img, kReaderMs, static_cast<std::uint32_t>(now_mono_ms & 0xFFFFFFFFU));
    put32(img, kResultAge, resultAgeMs(capture_mono_ms, now_mono_ms));
    img[kClockSync] = static_cast<std::uint16_t>(clock);
}

DecodedResult decode(std::span<const std::uint16_t, kResultRegisters> reg) {
    DecodedResult d;
    d.status = reg[kStatus];
    d.map_version = reg[kMapVersionReg];
    d.reader_ms = get32(reg, kReaderMs);
    d.age_ms = get32(reg, kResultAge);
    d.clock = reg[kClockSync] <= 2 ? static_cast<ClockSync>(reg[kClockSync]) : ClockSync::Unknown;
    auto& r = d.result;
    r.sequence = get32(reg, kSequence);
    r.capture_time_ms = 0;
    for (int i = 0; i < 4; ++i)
        r.capture_time_ms = (r.capture_time_ms << 16) | reg[kCaptureTime + i];
    r.frame_number = get32(reg, kFrameNumber);
    r.pattern_seen = (d.status & kPatternSeen) != 0;
    r.pose_valid = (d.status & kPoseValid) != 0;
    r.docking_valid = (d.status & kDockingValid) != 0;
    r.pose_ambiguous = (d.status & kPoseAmbiguous) != 0;
    auto s32 = [&](std::uint16_t at) { return static_cast<std::int32_t>(get32(reg, at)); };
    r.x_mm = s32(kPoseX) / 100.0;
    r.y_mm = s32(kPoseY) / 100.0;
    r.z_mm = s32(kPoseZ) / 100.0;
    r.roll_deg = s32(kRoll) / 1000.0;
    r.pitch_deg = s32(kPitch) / 1000.0;
    r.yaw_deg = s32(kYaw) / 1000.0;
    r.dock_x_mm = s32(kDockX) / 100.0;
    r.dock_y_mm = s32(kDockY) / 100.0;
    r.dock_theta_deg = s32(kDockTheta) / 1000.0;
    r.rms_px = reg[kRms] / 1000.0;
    r.submarker_mask = static_cast<std::uint8_t>(reg[kSubmarkerMask] & 0x0FU);
    r.id_top_right = reg[kIdTopRight] == 0xFFFFU ? -1 : reg[kIdTopRight];
    r.id_bottom_left = reg[kIdBottomLeft] == 0xFFFFU ? -1 : reg[kIdBottomLeft];
    r.read_by = static_cast<ReadBy>(reg[kReadBy]);
    const std::size_t n = std::min<std::size_t>(reg[kPayloadLength], kPayloadBytes);
    for (std::size_t i = 0; i < n; ++i) {
        const std::uint16_t v = reg[kPayload + i / 2];
        r.payload.push_back(static_cast<char>(i % 2 == 0 ? v >> 8 : v & 0xFFU));
    }
    auto& c = d.counters;
    c.reads = get32(reg, kReads);
    c.no_reads = get32(reg, kNoReads);
    c.dropped_frames = get32(reg, kDroppedFrames);
    c.fps = reg[kFps] / 10.0;
    c.latency_ms_p50 = reg[kLatencyP50] / 10.0;
    c.latency_ms_p99 = reg[kLatencyP99] / 10.0;
    c.uptime_s = get32(reg, kUptime);
    c.skipped_frames = get32(reg, kSkippedFrames);
    r.pose_status = static_cast<std::uint8_t>(std::min<std::uint16_t>(reg[kPoseStatus], 255));
    r.corners = static_cast<std::uint8_t>(std::min<std::uint16_t>(reg[kCorners], 255));
    r.sd_x_mm = reg[kSdX] / 100.0;
    r.sd_y_mm = reg[kSdX + 1] / 100.0;
    r.sd_z_mm = reg[kSdX + 2] / 100.0;
    r.sd_rx_deg = reg[kSdRx] / 1000.0;
    r.sd_ry_deg = reg[kSdRx + 1] / 1000.0;
    r.sd_rz_deg = reg[kSdRx + 2] / 1000.0;
    r.dock_sd_x_mm = reg[kDockSdX] / 100.0;
    r.dock_sd_y_mm = reg[kDockSdX + 1] / 100.0;
    r.dock_sd_theta_deg = reg[kDockSdTheta] / 1000.0;
    r.image_white = reg[kImageWhite];
    r.image_noise = reg[kImageNoise] / 100.0;
    return d;
}

std::optional<Exception> checkAccess(Access access, std::uint16_t address, std::uint16_t count) {
    if (count == 0) return Exception::IllegalDataValue;
    const bool in_result = within(address, count, 0, kResultRegisters);
    const bool in_control = within(address, count, kControlStart, kControlEnd);
    switch (access) {
    case Access::ReadInput:
        return in_result ? std::nullopt : std::optional{Exception::IllegalDataAddress};
    case Access::ReadHolding:
        return in_result || in_control ? std::nullopt : std::optional{Exception::IllegalDataAddress};
    case Access::WriteHolding:
        return in_control ? std::nullopt : std::optional{Exception::IllegalDataAddress};
    }
    return Exception::IllegalDataAddress;
}

std::optional<Exception> checkControlValues(std::uint16_t address, std::span<const std::uint16_t> values) {
    for (std::size_t i = 0; i < values.size(); ++i) {
        const auto reg = static_cast<std::uint32_t>(address + i);
        const std::uint16_t v = values[i];
        if (reg == kLight && v > 1) return Exception::IllegalDataValue;
        if ((reg == kTrigger || reg == kProfile) && v != 0) return Exception::IllegalDataValue; // reserved
    }
    return std::nullopt;
}

namespace {

constexpr std::uint8_t kDiagnostics = 0x08;
constexpr std::uint8_t kEncapsulated = 0x2B;    // FC43
constexpr std::uint8_t kReadDeviceId = 0x0E;    // its MEI type 14
constexpr std::uint8_t kConformityBasic = 0x81; // basic objects, stream and individual access

} // namespace

Cut cutFrame(std::span<const std::uint8_t> buffered) {
    if (buffered.size() < 6) return {};
    const std::size_t length = be16(buffered, 4);
    if (length < 2 || length > kMaxAdu - 6) return {Cut::Status::Invalid, 0};
    if (buffered.size() < 6 + length) return {};
    return {Cut::Status::Frame, 6 + length};
}

std::optional<Exception> checkRequest(std::span<const std::uint8_t> adu) {
    constexpr std::size_t kHeader = kMbapHeader; // transaction, protocol, length, unit
    if (adu.size() < kHeader + 1) return Exception::IllegalDataValue;
    if (6U + be16(adu, 4) != adu.size()) return Exception::IllegalDataValue; // the length field lies
    const std::uint8_t function = adu[kHeader];
    const std::span<const std::uint8_t> pdu = adu.subspan(kHeader);
    switch (function) {
    case 0x01:                                // read coils
    case 0x02:                                // read discrete inputs
    case 0x05:                                // write single coil
    case 0x0F:                                // write multiple coils
        return Exception::IllegalDataAddress; // the map has no bits
    case 0x03:
    case 0x04: {
        if (pdu.size() != 5) return Exception::IllegalDataValue;
        const std::uint16_t count = be16(pdu, 3);
        if (count < 1 || count > 125) return Exception::IllegalDataValue;
        return checkAccess(function == 0x04 ? Access::ReadInput : Access::ReadHolding, be16(pdu, 1), count);
    }
    case 0x06: {
        if (pdu.size() != 5) return Exception::IllegalDataValue;
        const std::uint16_t address = be16(pdu, 1);
        if (auto e = checkAccess(Access::WriteHolding, address, 1)) return e;
        const std::array<std::uint16_t, 1> value{be16(pdu, 3)};
        return checkControlValues(address, value);
    }
    case 0x10: {
        if (pdu.size() < 6) return Exception::IllegalDataValue;
        const std::uint16_t address = be16(pdu, 1), count = be16(pdu, 3);
        const std::uint8_t bytes = pdu[5];
        if (count < 1 || count > 123 || bytes != 2 * count || pdu.size() != 6U + bytes) {
            return Exception::IllegalDataValue;
        }
        if (auto e = checkAccess(Access::WriteHolding, address, count)) return e;
        std::array<std::uint16_t, kControlEnd - kControlStart> values{};
        for (std::uint16_t i = 0; i < count; ++i)
            values[i] = be16(pdu, 6U + 2U * i);
        return checkControlValues(address, std::span(values.data(), count));
    }
    case kDiagnostics: // only sub-function 0, return query data (any data, echoed)
        if (pdu.size() < 3) return Exception::IllegalDataValue;
        return be16(pdu, 1) == 0 ? std::nullopt : std::optional{Exception::IllegalFunction};
    case kEncapsulated: {
        if (pdu.size() < 2 || pdu[1] != kReadDeviceId) return Exception::IllegalFunction; // other MEI types
        if (pdu.size() != 4) return Exception::IllegalDataValue;
        const std::uint8_t code = pdu[2]; // 1 basic, 2 regular, 3 extended (stream), 4 one object
        return code >= 1 && code <= 4 ? std::nullopt : std::optional{Exception::IllegalDataValue};
    }
    default:
        return Exception::IllegalFunction;
    }
}

LocalReply localReply(std::span<const std::uint8_t> adu, const DeviceIdentity& identity) {
    LocalReply out;
    if (adu.size() < kMbapHeader + 1) return out;
    const std::span<const std::uint8_t> pdu = adu.subspan(kMbapHeader);
    if (pdu[0] == kDiagnostics) {
        out.pdu.assign(pdu.begin(), pdu.end());
        return out;
    }
    if (pdu[0] != kEncapsulated || pdu.size() != 4) return out;
    const std::array<const std::string*, 3> objects{&identity.vendor, &identity.product_code, &identity.revision};
    const std::uint8_t code = pdu[2];
    std::uint8_t first = pdu[3];
    std::uint8_t last = 2;
    if (code == 4) {
        if (first > 2) {
            out.exception = Exception::IllegalDataAddress;
            return out;
        }
        last = first;
    } else if (first > 2) {
        first = 0; // a stream from an id the category does not have starts again at its first (MB spec 6.21)
    }
    // A request for the regular or extended category is answered at the device's level, basic.
    out.pdu = {kEncapsulated,
               kReadDeviceId,
               code,
               kConformityBasic,
               0x00 /* no more follows */,
               0x00,
               static_cast<std::uint8_t>(last - first + 1)};
    for (std::uint8_t id = first; id <= last; ++id) {
        const std::string& value = *objects[id];
        const std::size_t n = std::min<std::size_t>(value.size(), 64); // 3 objects fit one PDU
        out.pdu.push_back(id);
        out.pdu.push_back(static_cast<std::uint8_t>(n));
        out.pdu.insert(out.pdu.end(), value.begin(), value.begin() + static_cast<std::ptrdiff_t>(n));
    }
    return out;
}

} // namespace fima::protocol::modbus
