#include "protocol/stream_frame.hpp"

#include <algorithm>
#include <cassert>

#include <zlib.h>

#include "protocol/stream_bytes.hpp"

namespace fima::protocol::stream {
namespace {

std::uint32_t le32(const std::uint8_t* p) {
    return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
           (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}

} // namespace

bool isCoreType(std::uint8_t type) {
    return type >= static_cast<std::uint8_t>(MessageType::Hello) &&
           type <= static_cast<std::uint8_t>(MessageType::Error);
}

bool isExtensionType(std::uint8_t type) { return type >= kFirstExtensionType; }

std::string_view messageTypeName(std::uint8_t type) {
    switch (type) {
    case static_cast<std::uint8_t>(MessageType::Hello):
        return "HELLO";
    case static_cast<std::uint8_t>(MessageType::Subscribe):
        return "SUBSCRIBE";
    case static_cast<std::uint8_t>(MessageType::Result):
        return "RESULT";
    case static_cast<std::uint8_t>(MessageType::Heartbeat):
        return "HEARTBEAT";
    case static_cast<std::uint8_t>(MessageType::Error):
        return "ERROR";
    default:
        return isExtensionType(type) ? "extension" : "unknown";
    }
}

std::uint32_t crc32(std::span<const std::uint8_t> bytes) {
    uLong crc = ::crc32(0L, Z_NULL, 0);
    // zlib takes uInt lengths: feed in pieces so that any span size is safe.
    std::size_t at = 0;
    while (at < bytes.size()) {
        const auto n = static_cast<uInt>(std::min<std::size_t>(bytes.size() - at, 1U << 30));
        crc = ::crc32(crc, bytes.data() + at, n);
        at += n;
    }
    return static_cast<std::uint32_t>(crc);
}

std::vector<std::uint8_t> encodeFrame(std::uint8_t type, Sequence sequence, std::span<const std::uint8_t> payload,
                                      std::uint8_t version) {
    assert(payload.size() <= kMaxPayloadLength);
    std::vector<std::uint8_t> out;
    out.reserve(kHeaderSize + payload.size() + kTrailerSize);
    ByteWriter w(out);
    for (std::uint8_t m : kMagic)
        w.u8(m);
    w.u8(version);
    w.u8(type);
    w.u16(0); // flags
    w.u32(static_cast<std::uint32_t>(payload.size()));
    w.u32(sequence);
    out.insert(out.end(), payload.begin(), payload.end());
    w.u32(crc32(out));
    return out;
}

std::string_view decodeErrorName(DecodeError e) {
    switch (e) {
    case DecodeError::BadMagic:
        return "bad magic (not a FIMA frame)";
    case DecodeError::FrameTooLarge:
        return "frame too large";
    case DecodeError::BadCrc:
        return "CRC mismatch";
    case DecodeError::BadVersion:
        return "version 0";
    case DecodeError::BadFlags:
        return "non-zero flags";
    case DecodeError::UnknownType:
        return "unknown message type";
    case DecodeError::SequenceGap:
        return "sequence gap";
    }
    return "decode error";
}

FrameDecoder::FrameDecoder(std::uint32_t max_payload) : max_payload_(std::min(max_payload, kMaxPayloadLength)) {}

FrameDecoder::Status FrameDecoder::fail(DecodeError e) {
    failed_ = true;
    error_ = e;
    buffer_.clear();
    return Status::Error;
}

FrameDecoder::Status FrameDecoder::next(std::span<const std::uint8_t>& input) {
    if (failed_) return Status::Error;
    while (true) {
        // Take only what the current step needs: never a byte of the next frame.
        const std::size_t take = std::min(want_ - buffer_.size(), input.size());
        buffer_.insert(buffer_.end(), input.begin(), input.begin() + static_cast<std::ptrdiff_t>(take));
        input = input.subspan(take);
        // The magic is checked as soon as its bytes are in, so that garbage is refused at once.
        const std::size_t magic_seen = std::min(buffer_.size(), std::size(kMagic));
        if (!std::equal(buffer_.begin(), buffer_.begin() + static_cast<std::ptrdiff_t>(magic_seen), kMagic))
            return fail(DecodeError::BadMagic);
        if (buffer_.size() < want_) return Status::NeedMore;
        if (want_ == kHeaderSize) {
            // Header complete: the length is checked before a byte of the payload is awaited.
            const std::uint32_t length = le32(&buffer_[8]);
            if (length > max_payload_) return fail(DecodeError::FrameTooLarge);
            want_ = kHeaderSize + length + kTrailerSize;
            continue;
        }
        break;
    }
    const std::size_t body = buffer_.size() - kTrailerSize;
    if (crc32(std::span(buffer_).first(body)) != le32(&buffer_[body])) return fail(DecodeError::BadCrc);
    const std::uint8_t version = buffer_[4];
    const std::uint8_t type = buffer_[5];
    const auto flags = static_cast<std::uint16_t>(buffer_[6] | (buffer_[7] << 8));
    const std::uint32_t sequence = le32(&buffer_[12]);
    if (version == 0) return fail(DecodeError::BadVersion);
    if (flags != 0) return fail(DecodeError::BadFlags);
    if (!isCoreType(type) && !isExtensionType(type)) return fail(DecodeError::UnknownType);
    if (sequence != static_cast<Sequence>(frames_)) return fail(DecodeError::SequenceGap);
    frame_.version = version;
    frame_.type = type;
    frame_.flags = flags;
    frame_.sequence = sequence;
    frame_.payload.assign(buffer_.begin() + kHeaderSize, buffer_.begin() + static_cast<std::ptrdiff_t>(body));
    ++frames_;
    buffer_.clear();
    want_ = kHeaderSize;
    return Status::Frame;
}

} // namespace fima::protocol::stream
