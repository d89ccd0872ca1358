// The stream's framing and messages: CRC, the incremental decoder, encode/decode round trips and
// the validation of every field.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/arrival_age.hpp"
#include "protocol/stream_frame.hpp"
#include "protocol/stream_messages.hpp"

using namespace fima::protocol;
using namespace fima::protocol::stream;

namespace {

// A view, never a copy: a literal's bytes live for the whole program, a string's as long as it does.
std::span<const std::uint8_t> bytesOf(std::string_view s) {
    return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

std::vector<std::uint8_t> session() {
    FrameEncoder enc;
    std::vector<std::uint8_t> out;
    auto add = [&](const std::vector<std::uint8_t>& f) { out.insert(out.end(), f.begin(), f.end()); };
    add(enc.encode(MessageType::Hello, encodePayload(Hello{1, 1, kCapResults, 15000, 1000, "fima-reader", {}})));
    ResultMessage r;
    r.result.sequence = 9;
    r.result.payload = "ST-042";
    r.result.pattern_seen = true;
    r.groups = kAllGroups;
    add(enc.encode(MessageType::Result, encodePayload(r)));
    add(enc.encode(MessageType::Heartbeat,
                   encodePayload(Heartbeat{5, 6, std::nullopt, std::nullopt, std::nullopt, {}})));
    add(encodeFrame(0x90, enc.next(), {}));
    return out;
}

} // namespace

TEST(StreamFrame, Crc32IsZlibs) {
    EXPECT_EQ(crc32(bytesOf("123456789")), 0xCBF43926U);
    EXPECT_EQ(crc32({}), 0U);
}

TEST(StreamFrame, HeaderLayoutIsLittleEndian) {
    const std::vector<std::uint8_t> payload = {0xAA, 0xBB};
    const auto f = encodeFrame(0x04, 0x01020304, payload);
    ASSERT_EQ(f.size(), kHeaderSize + 2 + kTrailerSize);
    EXPECT_EQ(std::string(f.begin(), f.begin() + 4), "FIMA");
    EXPECT_EQ(f[4], kVersion); // the newest, unless told
    EXPECT_EQ(f[5], 0x04);
    EXPECT_EQ(f[6], 0);
    EXPECT_EQ(f[7], 0);
    EXPECT_EQ(f[8], 2); // length
    EXPECT_EQ(f[11], 0);
    EXPECT_EQ(f[12], 0x04); // sequence, low byte first
    EXPECT_EQ(f[15], 0x01);
    const std::uint32_t crc = crc32(std::span(f).first(18));
    EXPECT_EQ(f[18], crc & 0xFF);
    EXPECT_EQ(f[21], crc >> 24);
}

TEST(StreamFrame, DecoderFedOneByteAtATime) {
    const auto bytes = session();
    FrameDecoder d;
    std::vector<Frame> frames;
    for (std::uint8_t b : bytes) {
        std::span<const std::uint8_t> one(&b, 1);
        const auto s = d.next(one);
        ASSERT_NE(s, FrameDecoder::Status::Error) << decodeErrorName(d.error());
        EXPECT_TRUE(one.empty());
        if (s == FrameDecoder::Status::Frame) frames.push_back(d.frame());
    }
    ASSERT_EQ(frames.size(), 4U);
    EXPECT_EQ(d.buffered(), 0U);
    for (std::size_t i = 0; i < frames.size(); ++i)
        EXPECT_EQ(frames[i].sequence, i);
    EXPECT_EQ(frames[3].type, 0x90);
    const auto r = decodeResult(frames[1].payload);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->result.payload, "ST-042");
}

TEST(StreamFrame, DecoderTakesNoByteOfTheNextFrame) {
    const auto bytes = session();
    std::mt19937 rng(7);
    for (int trial = 0; trial < 50; ++trial) {
        FrameDecoder d;
        std::size_t at = 0;
        int frames = 0;
        while (at < bytes.size()) {
            const std::size_t n = std::min<std::size_t>(1 + rng() % 64, bytes.size() - at);
            std::span<const std::uint8_t> in(bytes.data() + at, n);
            while (!in.empty()) {
                const std::size_t before = in.size();
                const auto s = d.next(in);
                ASSERT_NE(s, FrameDecoder::Status::Error);
                if (s == FrameDecoder::Status::Frame)
                    ++frames;
                else
                    EXPECT_TRUE(in.empty());
                EXPECT_LE(in.size(), before);
            }
            at += n;
        }
        EXPECT_EQ(frames, 4);
    }
}

TEST(StreamFrame, AHugeLengthIsRefusedBeforeItsPayload) {
    auto f = encodeFrame(0x03, 0, std::vector<std::uint8_t>(200, 0));
    FrameDecoder small(100);
    std::span<const std::uint8_t> header(f.data(), kHeaderSize);
    EXPECT_EQ(small.next(header), FrameDecoder::Status::Error);
    EXPECT_EQ(small.error(), DecodeError::FrameTooLarge);
    FrameDecoder big;
    std::span<const std::uint8_t> all(f);
    EXPECT_EQ(big.next(all), FrameDecoder::Status::Frame);
    f[8] = 0x01; // 65537 bytes: above kMaxPayloadLength
    f[9] = 0x00;
    f[10] = 0x01;
    FrameDecoder d;
    std::span<const std::uint8_t> again(f);
    EXPECT_EQ(d.next(again), FrameDecoder::Status::Error);
    EXPECT_EQ(d.error(), DecodeError::FrameTooLarge);
}

TEST(StreamFrame, GarbageIsRefusedAtItsFirstByte) {
    const std::string http = "GET / HTTP/1.1\r\n\r\n";
    auto first = bytesOf(http).first(1); // not a whole header: refused all the same
    FrameDecoder d;
    EXPECT_EQ(d.next(first), FrameDecoder::Status::Error);
    EXPECT_EQ(d.error(), DecodeError::BadMagic);
    auto fim = bytesOf("FIMX");
    FrameDecoder d2;
    EXPECT_EQ(d2.next(fim), FrameDecoder::Status::Error);
}

TEST(StreamFrame, EveryCorruptedByteIsCaught) {
    const auto good =
        encodeFrame(0x04, 0, encodePayload(Heartbeat{1, 2, std::nullopt, std::nullopt, std::nullopt, {}}));
    for (std::size_t i = 0; i < good.size(); ++i) {
        auto bad = good;
        bad[i] ^= 0x10;
        FrameDecoder d;
        std::span<const std::uint8_t> in(bad);
        FrameDecoder::Status s = FrameDecoder::Status::NeedMore;
        while (!in.empty() && (s = d.next(in)) == FrameDecoder::Status::NeedMore) {}
        // A corrupted length may leave the frame waiting for bytes that never come; anything else is an error.
        if (i >= 8 && i < 12 && s == FrameDecoder::Status::NeedMore) continue;
        EXPECT_EQ(s, FrameDecoder::Status::Error) << "byte " << i;
    }
}

TEST(StreamMessages, RoundTrips) {
    const Hello h{1, 4, 0xFFFFFFFF, 1, 2, "name \xE2\x9C\x93", {}};
    EXPECT_EQ(decodeHello(encodePayload(h)).value(), h);
    const Subscribe s{3'600'000, 0};
    EXPECT_EQ(decodeSubscribe(encodePayload(s)).value(), s);
    const Heartbeat b{std::numeric_limits<std::uint64_t>::max(), 1, std::nullopt, std::nullopt, std::nullopt, {}};
    EXPECT_EQ(decodeHeartbeat(encodePayload(b)).value(), b);
    const ErrorMessage e{999, std::string(kMaxErrorMessage, 'e')};
    EXPECT_EQ(decodeError(encodePayload(e)).value(), e);

    ResultMessage r;
    r.result.id_top_right = std::numeric_limits<std::int32_t>::max();
    r.result.pose_valid = true;
    r.result.x_mm = -1e300;
    r.result.payload = std::string(kMaxResultPayload, 'p');
    r.groups = kGroupIdentity | kGroupPose;
    r.dropped = std::numeric_limits<std::uint32_t>::max();
    const auto d = decodeResult(encodePayload(r));
    ASSERT_TRUE(d.ok());
    EXPECT_EQ(d->result.id_top_right, r.result.id_top_right);
    EXPECT_EQ(d->result.x_mm, -1e300);
    EXPECT_EQ(d->result.payload.size(), kMaxResultPayload);
    EXPECT_EQ(d->dropped, r.dropped);
    EXPECT_FALSE(d->counters.has_value());
}

TEST(StreamMessages, TheEncoderNeverSendsWhatTheDecoderRefuses) {
    ResultMessage r;
    r.result.pose_valid = true;
    r.result.docking_valid = true;
    r.result.yaw_deg = std::numeric_limits<double>::quiet_NaN();
    r.result.dock_x_mm = std::numeric_limits<double>::infinity();
    r.result.rms_px = std::numeric_limits<double>::infinity();
    r.result.id_bottom_left = -7;
    r.result.submarker_mask = 0xFF;
    r.result.payload = std::string(2000, 'x') + "\xFF";
    r.groups = 0xFF; // counters asked for but not given: left out
    const auto d = decodeResult(encodePayload(r));
    ASSERT_TRUE(d.ok()) << d.error().message;
    EXPECT_FALSE(d->result.pose_valid);
    EXPECT_FALSE(d->result.docking_valid);
    EXPECT_EQ(d->result.yaw_deg, 0);
    EXPECT_EQ(d->result.rms_px, 0);
    EXPECT_EQ(d->result.id_bottom_left, -1);
    EXPECT_EQ(d->result.submarker_mask, 0x0F);
    EXPECT_EQ(d->result.payload.size(), kMaxResultPayload);
    EXPECT_EQ(d->groups, kAllGroups & ~kGroupCounters & ~kGroupTiming); // neither given: left out
    Hello h;
    h.name = std::string(100, 'n');
    EXPECT_EQ(decodeHello(encodePayload(h))->name.size(), kMaxNameLength);
}

TEST(StreamMessages, EveryCutOfAResultIsRefused) {
    ResultMessage r;
    r.result.payload = "abc";
    r.counters = ReaderCounters{};
    r.groups = kAllGroups & ~kGroupValidity;
    const auto full = encodePayload(r);
    // Without its last 4 bytes (skipped_frames) it is the whole RESULT of a reader from before them.
    const std::size_t earlier = full.size() - 4;
    for (std::size_t n = 0; n < full.size(); ++n) {
        if (n != earlier) {
            EXPECT_FALSE(decodeResult(std::span(full).first(n)).ok()) << n << " of " << full.size() << " bytes";
        }
    }
    EXPECT_TRUE(decodeResult(std::span(full).first(earlier)).ok());
    EXPECT_TRUE(decodeResult(full).ok());
    // With the validity group after the counters (a reader that sends it always sends
    // skipped_frames too), every cut is refused.
    r.groups = kAllGroups;
    const auto all = encodePayload(r);
    EXPECT_EQ(all.size(), full.size() + 90);
    for (std::size_t n = 0; n < all.size(); ++n)
        EXPECT_FALSE(decodeResult(std::span(all).first(n)).ok()) << n << " of " << all.size() << " bytes";
    EXPECT_TRUE(decodeResult(all).ok());
}

TEST(StreamMessages, Utf8) {
    EXPECT_TRUE(isValidUtf8("plain"));
    EXPECT_TRUE(isValidUtf8("\xF0\x9F\x98\x80"));
    EXPECT_FALSE(isValidUtf8("\xC0\xAF"));         // overlong
    EXPECT_FALSE(isValidUtf8("\xED\xA0\x80"));     // surrogate
    EXPECT_FALSE(isValidUtf8("\xF4\x90\x80\x80")); // above U+10FFFF
    EXPECT_FALSE(isValidUtf8("\xE2\x9C"));         // cut
    EXPECT_EQ(sanitizeUtf8("a\xFF"
                           "b",
                           10),
              "a?b");
    EXPECT_EQ(sanitizeUtf8("ab\xE2\x9C\x93", 4), "ab"); // the check mark would cross the limit
}

TEST(StreamMessages, VersionNegotiation) {
    auto range = [](std::uint8_t low, std::uint8_t high) {
        Hello h;
        h.min_version = low;
        h.max_version = high;
        return h;
    };
    EXPECT_EQ(negotiateVersion(range(1, 3), range(1, 1)), std::optional<std::uint8_t>(1));
    EXPECT_EQ(negotiateVersion(range(2, 3), range(1, 5)), std::optional<std::uint8_t>(3));
    EXPECT_FALSE(negotiateVersion(range(2, 2), range(1, 1)).has_value());
    EXPECT_EQ(errorCodeFor(DecodeError::BadCrc), ErrorCode::BadCrc);
    EXPECT_EQ(errorCodeFor(DecodeError::SequenceGap), ErrorCode::SequenceError);
    EXPECT_EQ(errorCodeName(0xFFFF), "unknown error code");
}

// The arrival delay beyond the session's quickest frame: clocks with any origin, a frame held
// in buffers shows its wait, and the estimate does not drift with the crystals.
TEST(ArrivalDelay, MeasuresTheWaitBeyondTheQuickestFrame) {
    ArrivalDelay d;
    const double origin = 5'000'000.25; // this machine's clock minus the reader's: any constant
    EXPECT_DOUBLE_EQ(d.observe(1000, 1000 + origin + 0.4), 0.0);
    EXPECT_NEAR(d.observe(1016, 1016 + origin + 0.9), 0.5, 0.01);    // jitter (less the 100 ppm allowance)
    EXPECT_NEAR(d.observe(1032, 1032 + origin + 0.3), 0.0, 1e-6);    // a quicker one: the new minimum
    EXPECT_NEAR(d.observe(1048, 1048 + origin + 700.3), 700.0, 0.1); // sat in buffers 700 ms
    // The reader's clock 50 ppm slow for an hour: the quickest frames still read about 0.
    double worst = 0;
    for (int s = 1; s <= 3600; ++s) {
        const MonotonicMs sent = 1048 + 1000ULL * static_cast<MonotonicMs>(s);
        const double arrival = static_cast<double>(sent) * (1 + 50e-6) + origin + 0.3;
        worst = std::max(worst, d.observe(sent, arrival));
    }
    EXPECT_LT(worst, 0.2);
    d.reset();
    EXPECT_DOUBLE_EQ(d.observe(7, 99), 0.0);
}
