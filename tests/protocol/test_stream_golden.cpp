// Conformance: the golden frames of tests/data/protocol (written by make_golden.py, an independent
// encoder) against the C++ encoder, byte for byte, and decoded field by field.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <vector>

#include "protocol/stream_frame.hpp"
#include "protocol/stream_messages.hpp"

using namespace fima::protocol;
using namespace fima::protocol::stream;

namespace {

std::vector<std::uint8_t> golden(const std::string& name) {
    const auto path = std::filesystem::path(FIMA_SOURCE_DIR) / "tests" / "data" / "protocol" / name;
    std::ifstream in(path, std::ios::binary);
    EXPECT_TRUE(in.good()) << path;
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The golden frames are of version 1 unless named _v2.
std::vector<std::uint8_t> encoded(MessageType type, const std::vector<std::uint8_t>& payload, Sequence seq = 0,
                                  std::uint8_t version = 1) {
    return encodeFrame(static_cast<std::uint8_t>(type), seq, payload, version);
}

// Every frame of `bytes`, through one decoder; fails the test on a decode error.
std::vector<Frame> decodeAll(const std::vector<std::uint8_t>& bytes) {
    FrameDecoder d;
    std::vector<Frame> frames;
    std::span<const std::uint8_t> in(bytes);
    while (!in.empty()) {
        const auto status = d.next(in);
        EXPECT_NE(status, FrameDecoder::Status::Error) << decodeErrorName(d.error());
        if (status != FrameDecoder::Status::Frame) break;
        frames.push_back(d.frame());
    }
    EXPECT_EQ(d.buffered(), 0U);
    return frames;
}

template <typename T>
T decodeOnly(const std::string& name) {
    const auto frames = decodeAll(golden(name));
    EXPECT_EQ(frames.size(), 1U);
    auto m = decodeMessage(frames.at(0));
    EXPECT_TRUE(m.ok()) << (m.ok() ? "" : m.error().message);
    EXPECT_TRUE(std::holds_alternative<T>(*m));
    return std::get<T>(*m);
}

ResultMessage fullResult() {
    ResultMessage m;
    ReaderResult& r = m.result;
    r.sequence = 41;
    r.capture_time_ms = 1'700'000'000'123;
    r.frame_number = 1234;
    r.pattern_seen = r.pose_valid = r.docking_valid = r.pose_ambiguous = true;
    r.read_by = ReadBy::DataMatrix;
    r.submarker_mask = 0x0B;
    r.id_top_right = 134;
    r.id_bottom_left = 479;
    r.payload = "ST-042";
    r.x_mm = 12.5;
    r.y_mm = -3.25;
    r.z_mm = 250;
    r.roll_deg = 10;
    r.pitch_deg = -20;
    r.yaw_deg = 30;
    r.dock_x_mm = 400;
    r.dock_y_mm = -15;
    r.dock_theta_deg = 2.5;
    r.rms_px = 0.42;
    r.latency_ms = 12.5;
    m.counters = ReaderCounters{1000, 20, 2, 59.5, 14.25, 22.75, 3600, 7};
    m.groups = 0x1F; // the groups of the first release
    m.dropped = 3;
    return m;
}

Hello serverHello() { return Hello{1, 1, kCapResults | kCapCounters | kCapRateLimit, 15000, 1000, "fima-reader", {}}; }

void expectSameResult(const ResultMessage& a, const ResultMessage& b) {
    EXPECT_EQ(encodePayload(a), encodePayload(b)); // every field, as the wire carries it
    EXPECT_EQ(a.groups, b.groups);
    EXPECT_EQ(a.dropped, b.dropped);
    EXPECT_EQ(a.result.payload, b.result.payload);
    EXPECT_EQ(a.result.capture_time_ms, b.result.capture_time_ms);
    EXPECT_EQ(a.counters.has_value(), b.counters.has_value());
}

} // namespace

TEST(StreamGolden, HelloBothWays) {
    const Hello client{1, 1, 0, 5000, 0, "fima-stream-client", {}};
    EXPECT_EQ(encoded(MessageType::Hello, encodePayload(client)), golden("hello_client_v1.bin"));
    EXPECT_EQ(decodeOnly<Hello>("hello_client_v1.bin"), client);
    EXPECT_EQ(encoded(MessageType::Hello, encodePayload(serverHello())), golden("hello_server_v1.bin"));
    EXPECT_EQ(decodeOnly<Hello>("hello_server_v1.bin"), serverHello());
}

TEST(StreamGolden, ANewerClientsHelloIsReadByItsVersionOneFields) {
    const auto frames = decodeAll(golden("hello_client_v3_trailing_fields.bin"));
    ASSERT_EQ(frames.size(), 1U);
    EXPECT_EQ(frames[0].version, 3);
    const auto h = decodeHello(frames[0].payload);
    ASSERT_TRUE(h.ok());
    EXPECT_EQ(h->max_version, 3);
    EXPECT_EQ(h->capabilities, 0x100U); // unknown bits kept, ignored
    EXPECT_EQ(h->name, "future");
    EXPECT_EQ(negotiateVersion(*h, serverHello()), std::optional<std::uint8_t>(1));
}

TEST(StreamGolden, Subscribe) {
    const Subscribe s{100, 0x1F}; // the groups of the first release
    EXPECT_EQ(encoded(MessageType::Subscribe, encodePayload(s)), golden("subscribe_all_groups_10hz.bin"));
    EXPECT_EQ(decodeOnly<Subscribe>("subscribe_all_groups_10hz.bin"), s);
    EXPECT_EQ(decodeOnly<Subscribe>("subscribe_unknown_group_bits.bin").groups, 0xFFFFFF03U);
}

TEST(StreamGolden, ResultWithEveryGroup) {
    EXPECT_EQ(encoded(MessageType::Result, encodePayload(fullResult())), golden("result_all_groups.bin"));
    const auto m = decodeOnly<ResultMessage>("result_all_groups.bin");
    expectSameResult(m, fullResult());
    EXPECT_EQ(m.result.id_bottom_left, 479);
    EXPECT_DOUBLE_EQ(m.result.pitch_deg, -20);
    EXPECT_DOUBLE_EQ(m.result.dock_theta_deg, 2.5);
    ASSERT_TRUE(m.counters.has_value());
    EXPECT_EQ(m.counters->uptime_s, 3600U);
    EXPECT_DOUBLE_EQ(m.counters->latency_ms_p99, 22.75);
    EXPECT_EQ(m.counters->skipped_frames, 7U);
}

// A reader from before skipped_frames sent a counters group of 40 bytes: it decodes, as 0.
TEST(StreamGolden, ACountersGroupWithoutSkippedFramesReadsAsZero) {
    const auto m = decodeOnly<ResultMessage>("result_counters_without_skipped_frames.bin");
    ASSERT_TRUE(m.counters.has_value());
    EXPECT_EQ(m.counters->reads, 5U);
    EXPECT_EQ(m.counters->uptime_s, 60U);
    EXPECT_DOUBLE_EQ(m.counters->latency_ms_p99, 9.0);
    EXPECT_EQ(m.counters->skipped_frames, 0U);
}

TEST(StreamGolden, ResultWithoutAPattern) {
    ResultMessage m;
    m.result.sequence = 42;
    m.result.capture_time_ms = 1'700'000'000'140;
    m.result.frame_number = 1235;
    m.result.latency_ms = 9.75;
    m.groups = kGroupQuality;
    m.skipped = 5;
    EXPECT_EQ(encoded(MessageType::Result, encodePayload(m)), golden("result_no_pattern_quality_only.bin"));
    const auto d = decodeOnly<ResultMessage>("result_no_pattern_quality_only.bin");
    expectSameResult(d, m);
    EXPECT_FALSE(d.result.pattern_seen);
    EXPECT_EQ(d.result.id_top_right, -1); // absent group: defaults
    EXPECT_EQ(d.skipped, 5U);
}

TEST(StreamGolden, ResultWithAUtf8Payload) {
    ResultMessage m;
    m.result.sequence = 43;
    m.result.capture_time_ms = 1'700'000'000'157;
    m.result.frame_number = 1236;
    m.result.pattern_seen = true;
    m.result.read_by = ReadBy::DataMatrixBox;
    m.result.submarker_mask = 0x05;
    m.result.payload = "Dock \xC3\xBC-7 \xE2\x9C\x93";
    m.groups = kGroupIdentity;
    EXPECT_EQ(encoded(MessageType::Result, encodePayload(m)), golden("result_identity_utf8_payload.bin"));
    const auto d = decodeOnly<ResultMessage>("result_identity_utf8_payload.bin");
    EXPECT_EQ(d.result.payload, m.result.payload);
    EXPECT_EQ(d.result.read_by, ReadBy::DataMatrixBox);
    EXPECT_EQ(d.result.id_top_right, -1);
}

// The validity group (bit 5, added later in version 1): why the pose is not valid, the corners, the
// deviations and the image's white and noise. A receiver from before skips it (the next test).
TEST(StreamGolden, ResultWithTheValidityGroup) {
    ResultMessage m;
    m.result.sequence = 46;
    m.result.capture_time_ms = 1'700'000'000'200;
    m.result.frame_number = 1240;
    m.result.pattern_seen = true;
    m.result.read_by = ReadBy::IdsRegistry;
    m.result.pose_status = kPoseStatusUncertain;
    m.result.corners = 8;
    m.result.sd_x_mm = 0.25;
    m.result.sd_y_mm = 0.3;
    m.result.sd_z_mm = 1.75;
    m.result.sd_rx_deg = 1.5;
    m.result.sd_ry_deg = 1.25;
    m.result.sd_rz_deg = 0.125;
    m.result.dock_sd_x_mm = 3.5;
    m.result.dock_sd_y_mm = 4.25;
    m.result.dock_sd_theta_deg = 0.625;
    m.result.image_white = 41;
    m.result.image_noise = 9.5;
    m.groups = kGroupValidity;
    EXPECT_EQ(encoded(MessageType::Result, encodePayload(m)), golden("result_validity_group.bin"));
    const auto d = decodeOnly<ResultMessage>("result_validity_group.bin");
    expectSameResult(d, m);
    EXPECT_EQ(d.result.pose_status, kPoseStatusUncertain);
    EXPECT_EQ(d.result.corners, 8);
    EXPECT_DOUBLE_EQ(d.result.sd_ry_deg, 1.25);
    EXPECT_DOUBLE_EQ(d.result.dock_sd_theta_deg, 0.625);
    EXPECT_DOUBLE_EQ(d.result.image_noise, 9.5);
    // Without the group, the status is unknown (none), not "valid".
    m.groups = kGroupIdentity;
    EXPECT_EQ(decodeResult(encodePayload(m))->result.pose_status, kPoseStatusNone);
}

// The timing group (bit 6, added later in version 1): the reader's state, whether its wall clock is
// synchronised, the result's age when sent and the send time on the reader's monotonic clock.
TEST(StreamGolden, ResultWithTheTimingGroup) {
    ResultMessage m;
    m.result.sequence = 47;
    m.result.capture_time_ms = 1'700'000'000'300;
    m.result.frame_number = 1241;
    m.result.pattern_seen = true;
    m.result.read_by = ReadBy::DataMatrix;
    m.dropped = 2;
    m.timing = ResultTiming{kStateReady, ClockSync::Synchronised, 23, 86'400'000};
    m.groups = kGroupTiming;
    EXPECT_EQ(encoded(MessageType::Result, encodePayload(m)), golden("result_timing_group.bin"));
    const auto d = decodeOnly<ResultMessage>("result_timing_group.bin");
    expectSameResult(d, m);
    ASSERT_TRUE(d.timing.has_value());
    EXPECT_EQ(*d.timing, *m.timing);
    // Asked for without a value, it is left out (as counters are).
    m.timing.reset();
    EXPECT_EQ(decodeResult(encodePayload(m))->groups, 0);
}

TEST(StreamGolden, ANewerGroupAndTrailingBytesAreIgnored) {
    const auto d = decodeOnly<ResultMessage>("result_newer_group_and_trailing_bytes.bin");
    EXPECT_EQ(d.groups, 0x81); // bit 7: a later version's group, its bytes skipped
    EXPECT_EQ(d.result.payload, "X");
    EXPECT_EQ(d.result.id_top_right, 7);
    EXPECT_EQ(d.result.id_bottom_left, 8);
}

TEST(StreamGolden, HeartbeatErrorAndExtensions) {
    const Heartbeat h{1'700'000'001'000, 17, std::nullopt, std::nullopt, std::nullopt, {}};
    EXPECT_EQ(encoded(MessageType::Heartbeat, encodePayload(h)), golden("heartbeat.bin"));
    EXPECT_EQ(decodeOnly<Heartbeat>("heartbeat.bin"), h);
    // The reader state appended later in version 1; a HEARTBEAT without it (a client's, an older
    // server's) reads as none.
    const Heartbeat state{1'700'000'002'000, 0, std::uint16_t{kStateFault | kStateImageDegraded}, std::nullopt,
                          std::nullopt,      {}};
    EXPECT_EQ(encoded(MessageType::Heartbeat, encodePayload(state)), golden("heartbeat_reader_state.bin"));
    EXPECT_EQ(decodeOnly<Heartbeat>("heartbeat_reader_state.bin"), state);
    // The clocks after it.
    Heartbeat clocks{1'700'000'003'000, 4, std::uint16_t{kStateReady}, std::nullopt, std::nullopt, {}};
    clocks.clock = ClockSync::NotSynchronised;
    clocks.sent_mono_ms = 86'400'500;
    EXPECT_EQ(encoded(MessageType::Heartbeat, encodePayload(clocks)), golden("heartbeat_clocks.bin"));
    EXPECT_EQ(decodeOnly<Heartbeat>("heartbeat_clocks.bin"), clocks);
    const ErrorMessage e{static_cast<std::uint16_t>(ErrorCode::MalformedFrame), "bad magic (not a FIMA frame)"};
    EXPECT_EQ(encoded(MessageType::Error, encodePayload(e)), golden("error_malformed_frame.bin"));
    EXPECT_EQ(decodeOnly<ErrorMessage>("error_malformed_frame.bin"), e);
    const std::string vendor = "vendor data";
    EXPECT_EQ(encodeFrame(0x80, 0, std::span(reinterpret_cast<const std::uint8_t*>(vendor.data()), vendor.size()), 1),
              golden("extension_type_0x80_skipped.bin"));
    EXPECT_EQ(decodeOnly<Extension>("extension_type_0x80_skipped.bin").type, 0x80);
    EXPECT_EQ(decodeOnly<Extension>("empty_payload_extension_0xff.bin").type, 0xFF);
}

TEST(StreamGolden, AServerSessionInSequence) {
    FrameEncoder enc;
    std::vector<std::uint8_t> session = enc.encode(MessageType::Hello, encodePayload(serverHello()), 1);
    for (const auto& f :
         {enc.encode(MessageType::Result, encodePayload(fullResult()), 1),
          enc.encode(MessageType::Heartbeat,
                     encodePayload(Heartbeat{1'700'000'001'000, 17, std::nullopt, std::nullopt, std::nullopt, {}}), 1)})
        session.insert(session.end(), f.begin(), f.end());
    EXPECT_EQ(session, golden("stream_server_session.bin"));
    const auto frames = decodeAll(session);
    ASSERT_EQ(frames.size(), 3U);
    EXPECT_EQ(frames[2].sequence, 2U);
    EXPECT_EQ(frames[1].type, static_cast<std::uint8_t>(MessageType::Result));
}

TEST(StreamGolden, MalformedFramesAreRefusedWithTheirError) {
    const std::map<std::string, DecodeError> cases = {
        {"malformed_bad_magic.bin", DecodeError::BadMagic},
        {"malformed_bad_crc.bin", DecodeError::BadCrc},
        {"malformed_huge_length.bin", DecodeError::FrameTooLarge},
        {"malformed_unknown_core_type.bin", DecodeError::UnknownType},
        {"malformed_type_zero.bin", DecodeError::UnknownType},
        {"malformed_version_zero.bin", DecodeError::BadVersion},
        {"malformed_nonzero_flags.bin", DecodeError::BadFlags},
        {"malformed_sequence_gap.bin", DecodeError::SequenceGap},
        {"malformed_first_sequence_not_zero.bin", DecodeError::SequenceGap},
    };
    for (const auto& [name, want] : cases) {
        const auto bytes = golden(name);
        FrameDecoder d;
        std::span<const std::uint8_t> in(bytes);
        FrameDecoder::Status s = FrameDecoder::Status::NeedMore;
        while (!in.empty() && (s = d.next(in)) != FrameDecoder::Status::Error) {}
        EXPECT_EQ(s, FrameDecoder::Status::Error) << name;
        EXPECT_EQ(d.error(), want) << name << ": " << decodeErrorName(d.error());
        EXPECT_EQ(d.next(in), FrameDecoder::Status::Error) << name << ": an error is final";
    }
}

TEST(StreamGolden, TruncatedFramesWaitForMore) {
    for (const char* name : {"truncated_header.bin", "truncated_payload.bin"}) {
        const auto bytes = golden(name);
        FrameDecoder d;
        std::span<const std::uint8_t> in(bytes);
        EXPECT_EQ(d.next(in), FrameDecoder::Status::NeedMore) << name;
        EXPECT_TRUE(in.empty());
        EXPECT_EQ(d.buffered(), bytes.size()) << name << ": a cut frame is visible at the end of the stream";
    }
}

TEST(StreamGolden, PayloadsThatDoNotDecodeAreRefused) {
    for (const char* name : {"bad_payload_result_too_short.bin", "bad_payload_result_nan_pose.bin",
                             "bad_payload_result_payload_overruns.bin", "bad_payload_result_invalid_utf8.bin",
                             "bad_payload_hello_version_range.bin", "bad_payload_subscribe_interval.bin",
                             "bad_payload_result_v2_camera_zero.bin", "bad_payload_result_v2_no_camera.bin"}) {
        const auto frames = decodeAll(golden(name));
        ASSERT_EQ(frames.size(), 1U) << name;
        const auto m = decodeMessage(frames[0]);
        EXPECT_FALSE(m.ok()) << name;
    }
}

// Version 2 (several cameras): the frames make_golden.py writes from docs/protocol.md, the
// same bytes from this encoder, and the fields back from this decoder.
TEST(StreamGolden, VersionTwoHellosListTheServersCameras) {
    Hello server{1, 2, 0x3F, 15000, 1000, "fima-reader", {"front", "rear"}};
    EXPECT_EQ(encoded(MessageType::Hello, encodePayload(server), 0, 2), golden("hello_server_v2.bin"));
    const auto frames = decodeAll(golden("hello_server_v2.bin"));
    ASSERT_EQ(frames.size(), 1U);
    EXPECT_EQ(decodeServerHello(frames[0].payload, 2).value(), server);
    Hello without = server;
    without.cameras.clear();
    EXPECT_EQ(decodeHello(frames[0].payload).value(), without); // a HELLO's v1 fields; the list not read
    // A version 2 server's HELLO without its list is malformed; a version 1 one is what it was.
    const auto v1 = decodeAll(golden("hello_server_v1.bin"));
    EXPECT_FALSE(decodeServerHello(v1[0].payload, 2).ok());
    EXPECT_EQ(decodeServerHello(v1[0].payload, 1).value(), serverHello());

    const Hello client{1, 2, 0, 5000, 0, "amr-7", {}};
    EXPECT_EQ(encoded(MessageType::Hello, encodePayload(client), 0, 2), golden("hello_client_v2.bin"));
    EXPECT_EQ(decodeOnly<Hello>("hello_client_v2.bin"), client);
}

TEST(StreamGolden, VersionTwoSubscribeChoosesCameras) {
    const Subscribe s{0, 0x7F, 0x2};
    EXPECT_EQ(encoded(MessageType::Subscribe, encodePayload(s), 0, 2), golden("subscribe_cameras_v2.bin"));
    EXPECT_EQ(decodeOnly<Subscribe>("subscribe_cameras_v2.bin"), s);
    // Version 1 ignores the field, as a version 1 reader does.
    const auto frames = decodeAll(golden("subscribe_cameras_v2.bin"));
    EXPECT_EQ(decodeSubscribe(frames[0].payload, 1).value().cameras, 0U);
    // Every camera is the 8-byte SUBSCRIBE of version 1.
    EXPECT_EQ(encodePayload(Subscribe{0, 0x7F, 0}).size(), 8U);
}

TEST(StreamGolden, VersionTwoResultNamesItsCamera) {
    ResultMessage m;
    ReaderResult& r = m.result;
    r.sequence = 7;
    r.capture_time_ms = 1'700'000'000'500;
    r.frame_number = 77;
    r.pattern_seen = r.pose_valid = r.docking_valid = true;
    r.read_by = ReadBy::DataMatrix;
    r.submarker_mask = 0x0F;
    r.id_top_right = 134;
    r.id_bottom_left = 479;
    r.payload = "DAH-pattern";
    m.groups = kGroupIdentity | kGroupCounters;
    m.counters = ReaderCounters{7, 1, 0, 60.0, 5.5, 9.25, 3, 2};
    m.camera = ResultCamera{2, "rear"};
    EXPECT_EQ(encoded(MessageType::Result, encodePayload(m), 0, 2), golden("result_v2_camera.bin"));
    const auto d = decodeOnly<ResultMessage>("result_v2_camera.bin");
    expectSameResult(d, m);
    ASSERT_TRUE(d.camera.has_value());
    EXPECT_EQ(*d.camera, (ResultCamera{2, "rear"}));
    ASSERT_TRUE(d.counters.has_value());
    EXPECT_EQ(d.counters->skipped_frames, 2U);
    EXPECT_EQ(d.counters->uptime_s, 3U);
    // A version 1 RESULT has no camera (its results are camera 1's).
    EXPECT_FALSE(decodeOnly<ResultMessage>("result_all_groups.bin").camera.has_value());
}

TEST(StreamGolden, VersionTwoHeartbeatGivesEachCamerasState) {
    Heartbeat h{1'700'000'001'000, 0, std::uint16_t{kStateReady}, ClockSync::Synchronised, 123456, {0x0001, 0x0002}};
    EXPECT_EQ(encoded(MessageType::Heartbeat, encodePayload(h), 0, 2), golden("heartbeat_v2_camera_states.bin"));
    EXPECT_EQ(decodeOnly<Heartbeat>("heartbeat_v2_camera_states.bin"), h);
}
