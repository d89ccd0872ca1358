// The Modbus register map: encode/decode at the registers' resolution, word order, and the
// access rules (only the control block is writable; everything else is ILLEGAL DATA ADDRESS).
#include <gtest/gtest.h>

#include <vector>

#include "protocol/modbus_map.hpp"

using namespace fima::protocol;
using namespace fima::protocol::modbus;

namespace {

ReaderResult sample() {
    ReaderResult r;
    r.sequence = 0x12345678;
    r.capture_time_ms = 1797206400123ULL; // 2026-12-14
    r.frame_number = 987654;
    r.pattern_seen = r.pose_valid = r.docking_valid = true;
    r.read_by = ReadBy::DataMatrix;
    r.payload = "DAH-pattern";
    r.id_top_right = 134;
    r.id_bottom_left = 479;
    r.submarker_mask = 0x0B;
    r.x_mm = -12.345;
    r.y_mm = 3.21;
    r.z_mm = 250.006;
    r.roll_deg = -179.9994;
    r.pitch_deg = 12.3456;
    r.yaw_deg = -0.0004;
    r.dock_x_mm = 1234.56;
    r.dock_y_mm = -7.89;
    r.dock_theta_deg = 4.321;
    r.rms_px = 0.1234;
    return r;
}

std::vector<std::uint8_t> adu(const std::vector<std::uint8_t>& pdu) {
    // MBAP header: transaction 1, protocol 0, length, unit 1.
    std::vector<std::uint8_t> out;
    out.reserve(7 + pdu.size());
    for (const std::uint8_t b : {0x00, 0x01, 0x00, 0x00, 0x00, static_cast<int>(pdu.size() + 1), 0x01})
        out.push_back(b);
    for (const std::uint8_t b : pdu)
        out.push_back(b);
    return out;
}

} // namespace

TEST(ModbusMap, RoundTripAtTheRegistersResolution) {
    ReaderCounters c{1000, 20, 3, 59.94, 7.25, 11.75, 3600, 0x00012345};
    ServerFlags f;
    f.ready = f.result_available = f.light_on = true;
    const auto img = encode(sample(), c, f);
    const auto d = decode(img);
    EXPECT_EQ(d.map_version, kMapVersion);
    EXPECT_EQ(d.status, kReady | kPatternSeen | kPoseValid | kResultAvailable | kDockingValid | kLightOn);
    const auto& r = d.result;
    EXPECT_EQ(r.sequence, 0x12345678U);
    EXPECT_EQ(r.capture_time_ms, 1797206400123ULL);
    EXPECT_EQ(r.frame_number, 987654U);
    EXPECT_EQ(r.payload, "DAH-pattern");
    EXPECT_EQ(r.id_top_right, 134);
    EXPECT_EQ(r.id_bottom_left, 479);
    EXPECT_EQ(r.submarker_mask, 0x0B);
    EXPECT_EQ(r.read_by, ReadBy::DataMatrix);
    EXPECT_DOUBLE_EQ(r.x_mm, -12.35); // 0.01 mm, rounded half away from zero
    EXPECT_DOUBLE_EQ(r.y_mm, 3.21);
    EXPECT_DOUBLE_EQ(r.z_mm, 250.01);
    EXPECT_DOUBLE_EQ(r.roll_deg, -179.999);
    EXPECT_DOUBLE_EQ(r.pitch_deg, 12.346);
    EXPECT_DOUBLE_EQ(r.yaw_deg, -0.0);
    EXPECT_DOUBLE_EQ(r.dock_x_mm, 1234.56);
    EXPECT_DOUBLE_EQ(r.dock_y_mm, -7.89);
    EXPECT_DOUBLE_EQ(r.dock_theta_deg, 4.321);
    EXPECT_DOUBLE_EQ(r.rms_px, 0.123);
    EXPECT_EQ(d.counters.reads, 1000U);
    EXPECT_EQ(d.counters.no_reads, 20U);
    EXPECT_EQ(d.counters.dropped_frames, 3U);
    EXPECT_DOUBLE_EQ(d.counters.fps, 59.9);
    EXPECT_DOUBLE_EQ(d.counters.latency_ms_p50, 7.3);
    EXPECT_DOUBLE_EQ(d.counters.latency_ms_p99, 11.8);
    EXPECT_EQ(d.counters.uptime_s, 3600U);
    EXPECT_EQ(d.counters.skipped_frames, 0x00012345U);
}

// Map versions 2 to 5 (docs/modbus.md): version 1's registers 0-76 where they were, skipped frames
// at 77-78 (high word first), the finished bit 11 (version 2); the pose's status and uncertainty at
// 79-89, the image's white and noise at 90-91, the image-degraded bit 12 (version 3); the time
// registers at 92-96 (version 4); version 5 changed the control block's values only (above). A PLC
// that reads 0-76 (or 0-78, 0-91) sees what it saw.
TEST(ModbusMap, VersionsTwoToFiveOnlyAppend) {
    EXPECT_EQ(kMapVersion, 5);
    EXPECT_EQ(kResultRegisters, 97);
    EXPECT_EQ(kReaderMs, 92);
    EXPECT_EQ(kClockSync, 96);
    EXPECT_EQ(kUptime, 75);
    EXPECT_EQ(kSkippedFrames, 77);
    EXPECT_EQ(kPoseStatus, 79);
    EXPECT_EQ(kImageNoise, 91);
    ReaderCounters c;
    c.uptime_s = 0x00010002;
    c.skipped_frames = 0x00030004;
    ServerFlags f;
    auto img = encode(sample(), c, f);
    EXPECT_EQ(img[kMapVersionReg], 5);
    EXPECT_EQ(img[kUptime], 1);
    EXPECT_EQ(img[kUptime + 1], 2);
    EXPECT_EQ(img[kSkippedFrames], 3);
    EXPECT_EQ(img[kSkippedFrames + 1], 4);
    EXPECT_EQ(img[kStatus] & kFinished, 0);
    f.finished = true;
    img = encode(sample(), c, f);
    EXPECT_EQ(img[kStatus] & kFinished, 0x0800);
    EXPECT_EQ(img[kStatus] & (kReady | kFault), 0);
    f = {};
    f.image_degraded = f.fault = true;
    img = encode(sample(), c, f);
    EXPECT_EQ(img[kStatus] & kImageDegraded, 0x1000);
}

// Registers 92-96 are stamped at each read: the reader's millisecond counter (low 32 bits, high
// word first), the result's age then, the clock's state; an unknown capture reads 0xFFFFFFFF.
TEST(ModbusMap, EachReadIsStampedWithTheCounterAndTheResultsAge) {
    ResultImage img = encode(sample(), {}, {});
    stampRead(img, 0x1'0002'0003ULL, 0x1'0002'0003ULL - 250, ClockSync::Synchronised);
    EXPECT_EQ(img[kReaderMs], 0x0002);
    EXPECT_EQ(img[kReaderMs + 1], 0x0003);
    EXPECT_EQ(img[kResultAge], 0);
    EXPECT_EQ(img[kResultAge + 1], 250);
    EXPECT_EQ(img[kClockSync], 1);
    auto d = decode(img);
    EXPECT_EQ(d.reader_ms, 0x00020003U);
    EXPECT_EQ(d.age_ms, 250U);
    EXPECT_EQ(d.clock, ClockSync::Synchronised);
    stampRead(img, 5000, 0, ClockSync::NotSynchronised);
    d = decode(img);
    EXPECT_EQ(d.age_ms, kAgeUnknown);
    EXPECT_EQ(d.clock, ClockSync::NotSynchronised);
    stampRead(img, 5000, 6000, ClockSync::Unknown); // a capture "after" the read: age 0, never wrapped
    EXPECT_EQ(decode(img).age_ms, 0U);
}

TEST(ModbusMap, ThePosesStatusAndUncertainty) {
    ReaderResult r = sample();
    r.pose_status = kPoseStatusValid;
    r.corners = 16;
    r.sd_x_mm = 0.123;
    r.sd_y_mm = 0.2;
    r.sd_z_mm = 1.006;
    r.sd_rx_deg = 0.4567;
    r.sd_ry_deg = 0.5;
    r.sd_rz_deg = 0.0123;
    r.dock_sd_x_mm = 2.5;
    r.dock_sd_y_mm = 700; // saturates at 655.35 mm
    r.dock_sd_theta_deg = 0.25;
    r.image_white = 187.4;
    r.image_noise = 3.456;
    auto img = encode(r, {}, {});
    EXPECT_EQ(img[kPoseStatus], 0);
    EXPECT_EQ(img[kCorners], 16);
    EXPECT_EQ(img[kSdX], 12);
    EXPECT_EQ(img[kSdX + 2], 101);
    EXPECT_EQ(img[kSdRx], 457);
    EXPECT_EQ(img[kDockSdX + 1], 65535);
    EXPECT_EQ(img[kDockSdTheta], 250);
    EXPECT_EQ(img[kImageWhite], 187);
    EXPECT_EQ(img[kImageNoise], 346);
    const auto d = decode(img).result;
    EXPECT_EQ(d.corners, 16);
    EXPECT_DOUBLE_EQ(d.sd_x_mm, 0.12);
    EXPECT_DOUBLE_EQ(d.sd_ry_deg, 0.5);
    EXPECT_DOUBLE_EQ(d.sd_rz_deg, 0.012);
    EXPECT_DOUBLE_EQ(d.dock_sd_theta_deg, 0.25);
    EXPECT_DOUBLE_EQ(d.image_noise, 3.46);
    // A refused pose: its status and deviations are there (why), its values are not (0).
    r.pose_valid = r.docking_valid = false;
    r.pose_status = kPoseStatusUncertain;
    img = encode(r, {}, {});
    EXPECT_EQ(img[kPoseStatus], 6);
    EXPECT_EQ(img[kSdRx], 457);
    EXPECT_EQ(img[kPoseX], 0);
    EXPECT_EQ(img[kDockX], 0);
    EXPECT_EQ(img[kStatus] & (kPoseValid | kDockingValid), 0);
    // Nothing attempted: 255.
    EXPECT_EQ(encode(ReaderResult{}, {}, {})[kPoseStatus], 255);
}

TEST(ModbusMap, WordOrderIsHighWordFirstAndTwosComplement) {
    const auto img = encode(sample(), {}, {});
    EXPECT_EQ(img[kSequence], 0x1234);
    EXPECT_EQ(img[kSequence + 1], 0x5678);
    // x = -12.35 mm = -1235 = 0xFFFFFB2D
    EXPECT_EQ(img[kPoseX], 0xFFFF);
    EXPECT_EQ(img[kPoseX + 1], 0xFB2D);
    // Payload bytes: first byte in the high byte.
    EXPECT_EQ(img[kPayload], ('D' << 8) | 'A');
    EXPECT_EQ(img[kPayloadLength], 11);
}

TEST(ModbusMap, NothingStaleWhenNothingIsRead) {
    ReaderResult r = sample();
    r.pattern_seen = r.pose_valid = r.docking_valid = false;
    const auto img = encode(r, {}, {});
    EXPECT_EQ(img[kStatus] & (kPatternSeen | kPoseValid | kDockingValid), 0);
    EXPECT_EQ(img[kPoseX], 0);
    EXPECT_EQ(img[kPoseZ + 1], 0);
    EXPECT_EQ(img[kDockX + 1], 0);
    EXPECT_EQ(img[kPayloadLength], 0);
    EXPECT_EQ(img[kPayload], 0);
    EXPECT_EQ(img[kIdTopRight], 0xFFFF);
    EXPECT_EQ(decode(img).result.id_top_right, -1);
}

TEST(ModbusMap, LongPayloadsAreTruncatedAndFlagged) {
    ReaderResult r = sample();
    r.payload = std::string(100, 'x');
    const auto img = encode(r, {}, {});
    EXPECT_NE(img[kStatus] & kPayloadTruncated, 0);
    EXPECT_EQ(img[kPayloadLength], 100);
    EXPECT_EQ(decode(img).result.payload, std::string(64, 'x'));
    EXPECT_EQ(img[kReads], 0); // the payload did not spill into the counters
}

TEST(ModbusMap, ValuesSaturateInsteadOfWrapping) {
    ReaderResult r = sample();
    r.x_mm = 1e9;
    r.y_mm = -1e9;
    r.rms_px = 1e6;
    const auto d = decode(encode(r, {}, {}));
    EXPECT_DOUBLE_EQ(d.result.x_mm, 2147483647 / 100.0);
    EXPECT_DOUBLE_EQ(d.result.y_mm, -2147483648 / 100.0);
    EXPECT_DOUBLE_EQ(d.result.rms_px, 65.535);
}

TEST(ModbusMap, AccessRules) {
    EXPECT_FALSE(checkAccess(Access::ReadInput, 0, kResultRegisters));
    EXPECT_FALSE(checkAccess(Access::ReadHolding, 0, kResultRegisters));
    EXPECT_FALSE(checkAccess(Access::ReadHolding, kControlStart, 4));
    EXPECT_EQ(checkAccess(Access::ReadInput, 0, kResultRegisters + 1), Exception::IllegalDataAddress);
    EXPECT_EQ(checkAccess(Access::ReadInput, kControlStart, 1), Exception::IllegalDataAddress);
    EXPECT_EQ(checkAccess(Access::ReadHolding, 90, 20), Exception::IllegalDataAddress); // spans a hole
    EXPECT_EQ(checkAccess(Access::ReadHolding, 60000, 1), Exception::IllegalDataAddress);
    EXPECT_EQ(checkAccess(Access::ReadHolding, 0xFFFF, 2), Exception::IllegalDataAddress); // no wrap-around
    EXPECT_EQ(checkAccess(Access::WriteHolding, 0, 1), Exception::IllegalDataAddress);     // results are read-only
    EXPECT_EQ(checkAccess(Access::WriteHolding, kControlEnd - 1, 2), Exception::IllegalDataAddress);
    EXPECT_FALSE(checkAccess(Access::WriteHolding, kTrigger, 4));
    EXPECT_EQ(checkAccess(Access::ReadInput, 0, 0), Exception::IllegalDataValue);
    const std::vector<std::uint16_t> ok = {0, 0x1234, 1, 0}; // the whole block, reserved ones 0
    EXPECT_FALSE(checkControlValues(kTrigger, ok));
    const std::vector<std::uint16_t> light2 = {2};
    EXPECT_EQ(checkControlValues(kLight, light2), Exception::IllegalDataValue);
    // Version 5: the reserved registers take 0 only (no triggered mode, no profiles).
    const std::vector<std::uint16_t> one = {1};
    EXPECT_EQ(checkControlValues(kTrigger, one), Exception::IllegalDataValue);
    EXPECT_EQ(checkControlValues(kProfile, one), Exception::IllegalDataValue);
    const std::vector<std::uint16_t> block_with_trigger = {1, 0x1234, 1, 0};
    EXPECT_EQ(checkControlValues(kTrigger, block_with_trigger), Exception::IllegalDataValue);
}

TEST(ModbusMap, WholeRequests) {
    EXPECT_FALSE(checkRequest(adu({0x04, 0x00, 0x00, 0x00, kResultRegisters})));
    EXPECT_FALSE(checkRequest(adu({0x03, 0x00, 0x64, 0x00, 0x04})));
    EXPECT_EQ(checkRequest(adu({0x04, 0x00, 0x64, 0x00, 0x01})), Exception::IllegalDataAddress);
    EXPECT_EQ(checkRequest(adu({0x04, 0x00, 0x00, 0x00, 0x00})), Exception::IllegalDataValue); // count 0
    EXPECT_EQ(checkRequest(adu({0x04, 0x00, 0x00, 0x00, 0x7E})), Exception::IllegalDataValue); // count 126
    EXPECT_FALSE(checkRequest(adu({0x06, 0x00, 0x66, 0x00, 0x01})));                           // light on
    EXPECT_EQ(checkRequest(adu({0x06, 0x00, 0x66, 0x00, 0x02})), Exception::IllegalDataValue);
    EXPECT_EQ(checkRequest(adu({0x06, 0x00, 0x00, 0x00, 0x01})), Exception::IllegalDataAddress);
    EXPECT_FALSE(checkRequest(adu({0x10, 0x00, 0x64, 0x00, 0x02, 0x04, 0x00, 0x00, 0x00, 0x07})));
    EXPECT_EQ(checkRequest(adu({0x10, 0x00, 0x64, 0x00, 0x02, 0x04, 0x00, 0x01, 0x00, 0x07})),
              Exception::IllegalDataValue); // the reserved trigger register takes 0 only
    EXPECT_EQ(checkRequest(adu({0x10, 0x00, 0x64, 0x00, 0x02, 0x03, 0x00, 0x00, 0x00})),
              Exception::IllegalDataValue); // byte count disagrees
    EXPECT_EQ(checkRequest(adu({0x10, 0x00, 0x64, 0x00, 0x02, 0x04, 0x00, 0x00})),
              Exception::IllegalDataValue); // truncated
    EXPECT_EQ(checkRequest(adu({0x10, 0x00, 0x10, 0x00, 0x01, 0x02, 0x00, 0x01})), Exception::IllegalDataAddress);
    EXPECT_EQ(checkRequest(adu({0x01, 0x00, 0x00, 0x00, 0x01})), Exception::IllegalDataAddress); // no coils
    EXPECT_EQ(checkRequest(adu({0x04})), Exception::IllegalDataValue);
    EXPECT_EQ(checkRequest(std::vector<std::uint8_t>{0x00, 0x01}), Exception::IllegalDataValue);
    // A PDU longer than its function's (the MBAP length counts the extra byte) is malformed.
    EXPECT_EQ(checkRequest(adu({0x04, 0x00, 0x00, 0x00, 0x01, 0x00})), Exception::IllegalDataValue);
    EXPECT_EQ(checkRequest(adu({0x06, 0x00, 0x66, 0x00, 0x01, 0x00})), Exception::IllegalDataValue);
    EXPECT_EQ(checkRequest(adu({0x10, 0x00, 0x64, 0x00, 0x01, 0x02, 0x00, 0x01, 0x00})), Exception::IllegalDataValue);
    // An MBAP length that disagrees with the ADU given.
    auto lying = adu({0x04, 0x00, 0x00, 0x00, 0x01});
    lying[5] = 7;
    EXPECT_EQ(checkRequest(lying), Exception::IllegalDataValue);
    // FC08: sub-function 0 only; FC43: MEI 14 with read codes 1-4 only.
    EXPECT_FALSE(checkRequest(adu({0x08, 0x00, 0x00})));
    EXPECT_FALSE(checkRequest(adu({0x08, 0x00, 0x00, 0xA5, 0x37})));
    EXPECT_EQ(checkRequest(adu({0x08, 0x00, 0x0A, 0x00, 0x00})), Exception::IllegalFunction);
    EXPECT_EQ(checkRequest(adu({0x08, 0x00})), Exception::IllegalDataValue);
    EXPECT_FALSE(checkRequest(adu({0x2B, 0x0E, 0x01, 0x00})));
    EXPECT_FALSE(checkRequest(adu({0x2B, 0x0E, 0x04, 0x02})));
    EXPECT_EQ(checkRequest(adu({0x2B, 0x0E, 0x05, 0x00})), Exception::IllegalDataValue);
    EXPECT_EQ(checkRequest(adu({0x2B, 0x0E, 0x01})), Exception::IllegalDataValue);
    EXPECT_EQ(checkRequest(adu({0x2B, 0x0D, 0x01, 0x00})), Exception::IllegalFunction);
}

TEST(ModbusMap, FramingFollowsTheMbapLengthAlone) {
    using S = Cut::Status;
    const auto read = adu({0x04, 0x00, 0x00, 0x00, 0x01});
    EXPECT_EQ(cutFrame(std::span(read).first(5)).status, S::Incomplete);
    EXPECT_EQ(cutFrame(std::span(read).first(read.size() - 1)).status, S::Incomplete);
    EXPECT_EQ(cutFrame(read).status, S::Frame);
    EXPECT_EQ(cutFrame(read).size, read.size());
    // A function nobody knows frames all the same; the next request starts right after it.
    auto two = adu({0x41, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06});
    const std::size_t first = two.size();
    two.insert(two.end(), read.begin(), read.end());
    EXPECT_EQ(cutFrame(two).size, first);
    EXPECT_EQ(cutFrame(std::span(two).subspan(first)).size, read.size());
    // Lengths no Modbus TCP frame has.
    for (const std::uint16_t length : {0, 1, 255, 0xFFFF}) {
        std::vector<std::uint8_t> bad{
            0x00, 0x01, 0x00, 0x00, static_cast<std::uint8_t>(length >> 8), static_cast<std::uint8_t>(length & 0xFF),
            0x01};
        EXPECT_EQ(cutFrame(bad).status, S::Invalid) << length;
    }
}

TEST(ModbusMap, LocalRepliesEchoDiagnosticsAndIdentifyTheDevice) {
    const DeviceIdentity id{"Vendor", "prod", "1.2"};
    const auto echo = adu({0x08, 0x00, 0x00, 0xBE, 0xEF});
    EXPECT_EQ(localReply(echo, id).pdu, (std::vector<std::uint8_t>{0x08, 0x00, 0x00, 0xBE, 0xEF}));
    // Stream access from an object the basic category lacks starts again at object 0.
    EXPECT_EQ(localReply(adu({0x2B, 0x0E, 0x01, 0x09}), id).pdu,
              (std::vector<std::uint8_t>{0x2B, 0x0E, 0x01, 0x81, 0x00, 0x00, 0x03, 0x00, 0x06, 'V',  'e', 'n', 'd',
                                         'o',  'r',  0x01, 0x04, 'p',  'r',  'o',  'd',  0x02, 0x03, '1', '.', '2'}));
    // The regular category (2) is answered at the device's level: the basic objects from 1 on.
    EXPECT_EQ(localReply(adu({0x2B, 0x0E, 0x02, 0x01}), id).pdu,
              (std::vector<std::uint8_t>{0x2B, 0x0E, 0x02, 0x81, 0x00, 0x00, 0x02, 0x01, 0x04, 'p', 'r', 'o', 'd', 0x02,
                                         0x03, '1', '.', '2'}));
    EXPECT_EQ(localReply(adu({0x2B, 0x0E, 0x04, 0x03}), id).exception, Exception::IllegalDataAddress);
    EXPECT_TRUE(localReply(adu({0x04, 0x00, 0x00, 0x00, 0x01}), id).pdu.empty()); // libmodbus's to answer
}
