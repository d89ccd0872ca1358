// libFuzzer target: arbitrary bytes into the stream's frame decoder, and every frame decoded into
// its message. Beyond the sanitizers' checks it aborts when
// - the decoder takes more bytes than it is given, or holds more than one frame's worth;
// - feeding the input whole, one byte at a time, or in chunks gives different frames or a
//   different final error (the decoder must not depend on how TCP splits the stream);
// - a decoded message re-encodes to a payload that does not decode to the same message.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <variant>
#include <vector>

#include "protocol/stream_frame.hpp"
#include "protocol/stream_messages.hpp"

namespace ps = fima::protocol::stream;

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

template <typename T, typename Decode>
void roundTrip(const T& m, Decode decode) {
    const auto again = decode(ps::encodePayload(m));
    check(again.ok());
    check(ps::encodePayload(*again) == ps::encodePayload(m));
}

// Each message decoded as the version in its frame's header says (version 2 adds fields).
void checkMessage(const ps::Frame& frame) {
    const std::uint8_t v = frame.version;
    const auto message = ps::decodeMessage(frame);
    if (!message) return;
    if (const auto* m = std::get_if<ps::Hello>(&*message)) {
        roundTrip(*m, [](std::span<const std::uint8_t> p) { return ps::decodeHello(p); });
        // As a server's HELLO of that version: with the camera list of version 2.
        if (const auto server = ps::decodeServerHello(frame.payload, v))
            roundTrip(*server, [v](std::span<const std::uint8_t> p) { return ps::decodeServerHello(p, v); });
    } else if (const auto* s = std::get_if<ps::Subscribe>(&*message)) {
        roundTrip(*s, [v](std::span<const std::uint8_t> p) { return ps::decodeSubscribe(p, v); });
    } else if (const auto* r = std::get_if<ps::ResultMessage>(&*message)) {
        roundTrip(*r, [v](std::span<const std::uint8_t> p) { return ps::decodeResult(p, v); });
    } else if (const auto* h = std::get_if<ps::Heartbeat>(&*message)) {
        roundTrip(*h, [v](std::span<const std::uint8_t> p) { return ps::decodeHeartbeat(p, v); });
    } else if (const auto* e = std::get_if<ps::ErrorMessage>(&*message)) {
        roundTrip(*e, [](std::span<const std::uint8_t> p) { return ps::decodeError(p); });
    }
}

struct Outcome {
    std::vector<ps::Frame> frames;
    bool failed = false;
    ps::DecodeError error = ps::DecodeError::BadMagic;
    std::size_t buffered = 0;
};

Outcome decodeInChunks(std::span<const std::uint8_t> data, std::size_t chunk) {
    Outcome out;
    ps::FrameDecoder decoder;
    while (!data.empty() && !out.failed) {
        std::span<const std::uint8_t> in = data.first(std::min(chunk, data.size()));
        data = data.subspan(in.size());
        while (!in.empty()) {
            const std::size_t before = in.size();
            const auto status = decoder.next(in);
            check(in.size() <= before);
            check(decoder.buffered() <= ps::kHeaderSize + ps::kMaxPayloadLength + ps::kTrailerSize);
            if (status == ps::FrameDecoder::Status::Error) {
                out.failed = true;
                out.error = decoder.error();
                break;
            }
            if (status == ps::FrameDecoder::Status::Frame)
                out.frames.push_back(decoder.frame());
            else
                check(in.empty());
        }
    }
    out.buffered = out.failed ? 0 : decoder.buffered();
    return out;
}

bool same(const Outcome& a, const Outcome& b) {
    if (a.failed != b.failed || a.frames.size() != b.frames.size() || a.buffered != b.buffered) return false;
    if (a.failed && a.error != b.error) return false;
    for (std::size_t i = 0; i < a.frames.size(); ++i) {
        const auto& x = a.frames[i];
        const auto& y = b.frames[i];
        if (x.type != y.type || x.version != y.version || x.sequence != y.sequence || x.payload != y.payload)
            return false;
    }
    return true;
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::span<const std::uint8_t> all(data, size);
    const Outcome whole = decodeInChunks(all, size == 0 ? 1 : size);
    for (const auto& f : whole.frames)
        checkMessage(f);
    check(same(whole, decodeInChunks(all, 1)));
    check(same(whole, decodeInChunks(all, 1 + size % 61)));
    // The payload decoders on raw input too.
    (void)ps::decodeHello(all);
    (void)ps::decodeSubscribe(all);
    (void)ps::decodeResult(all);
    (void)ps::decodeHeartbeat(all);
    (void)ps::decodeError(all);
    return 0;
}
