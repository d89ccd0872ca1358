// The binary stream's framing (docs/protocol.md §2): every message travels in one frame
//
//   offset size  field
//        0    4  magic "FIMA" (46 49 4D 41)
//        4    1  version (1; 0 is never valid)
//        5    1  message type
//        6    2  flags (0 in version 1)
//        8    4  payload length N (at most kMaxPayloadLength)
//       12    4  sequence: the sender's frame counter on this connection, 0 first, +1 per frame
//       16    N  payload
//     16+N    4  CRC-32 (zlib's, IEEE 802.3) of bytes 0 .. 16+N-1: header and payload
//
// every integer little-endian. FrameDecoder takes bytes as they arrive and yields whole frames or
// the error that ends the connection; it never buffers more than one frame.
// Thread-safety: the free functions are reentrant; FrameDecoder and FrameEncoder are thread-bound.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

namespace fima::protocol::stream {

inline constexpr std::uint8_t kVersion = 2;               // the newest version this code speaks (2: cameras)
inline constexpr std::uint8_t kMinVersion = 1;            // the oldest
inline constexpr std::size_t kHeaderSize = 16;            // bytes before the payload
inline constexpr std::size_t kTrailerSize = 4;            // the CRC after it
inline constexpr std::uint32_t kMaxPayloadLength = 65536; // larger frames are refused unread
inline constexpr std::uint8_t kMagic[4] = {'F', 'I', 'M', 'A'};
inline constexpr std::uint16_t kDefaultPort = 5020;

using Sequence = std::uint32_t; // frame counter, wraps at 2^32

// Message types 0x01-0x7F are core: a receiver that does not know one refuses the frame. Types
// 0x80-0xFF are extensions: a receiver that does not know one skips it.
enum class MessageType : std::uint8_t {
    Hello = 0x01,
    Subscribe = 0x02,
    Result = 0x03,
    Heartbeat = 0x04,
    Error = 0x05,
};
inline constexpr std::uint8_t kFirstExtensionType = 0x80;
[[nodiscard]] bool isCoreType(std::uint8_t type);      // one of MessageType
[[nodiscard]] bool isExtensionType(std::uint8_t type); // 0x80-0xFF
[[nodiscard]] std::string_view messageTypeName(std::uint8_t type);

struct Frame {
    std::uint8_t version = kVersion;
    std::uint8_t type = 0; // a MessageType or an extension type
    std::uint16_t flags = 0;
    Sequence sequence = 0;
    std::vector<std::uint8_t> payload;
};

// CRC-32 as zlib computes it (reflected polynomial 0xEDB88320, initial and final XOR 0xFFFFFFFF);
// crc32("123456789") = 0xCBF43926.
[[nodiscard]] std::uint32_t crc32(std::span<const std::uint8_t> bytes);

// The whole frame: header, payload, CRC. The payload must not exceed kMaxPayloadLength (asserted:
// the encoders in stream_messages.hpp stay far below it).
[[nodiscard]] std::vector<std::uint8_t> encodeFrame(std::uint8_t type, Sequence sequence,
                                                    std::span<const std::uint8_t> payload,
                                                    std::uint8_t version = kVersion);

// Numbers a connection's outgoing frames 0, 1, 2, ...
class FrameEncoder {
  public:
    [[nodiscard]] std::vector<std::uint8_t> encode(MessageType type, std::span<const std::uint8_t> payload,
                                                   std::uint8_t version = kVersion) {
        return encodeFrame(static_cast<std::uint8_t>(type), next_++, payload, version);
    }
    [[nodiscard]] Sequence next() const { return next_; }

  private:
    Sequence next_ = 0;
};

// Why a byte stream is not a valid sequence of frames. Each ends the connection (docs/protocol.md
// §6 gives the ERROR code each is answered with).
enum class DecodeError : std::uint8_t {
    BadMagic,      // the first four bytes of a frame are not "FIMA"
    FrameTooLarge, // the length field exceeds the decoder's maximum (refused before the payload)
    BadCrc,        // the CRC does not match header and payload
    BadVersion,    // version 0
    BadFlags,      // flags other than 0 (version 1 defines none)
    UnknownType,   // a core type (0x00-0x7F) this version does not define
    SequenceGap,   // the sequence is not the previous frame's + 1 (the first frame's must be 0)
};
[[nodiscard]] std::string_view decodeErrorName(DecodeError e);

class FrameDecoder {
  public:
    enum class Status : std::uint8_t { NeedMore, Frame, Error };

    // `max_payload` at most kMaxPayloadLength; a smaller value is the receiver's own limit.
    explicit FrameDecoder(std::uint32_t max_payload = kMaxPayloadLength);

    // Takes bytes from the front of `input` (advancing it) up to the end of one frame at most.
    // NeedMore: `input` is used up and the frame is incomplete. Frame: frame() holds it; `input`
    // may hold more. Error: error() says why; every later call returns Error again (an error
    // closes the connection: there is no resynchronisation).
    [[nodiscard]] Status next(std::span<const std::uint8_t>& input);

    [[nodiscard]] const Frame& frame() const { return frame_; }
    [[nodiscard]] Frame& frame() { return frame_; }
    [[nodiscard]] DecodeError error() const { return error_; }
    // Bytes of an incomplete frame held (to tell a clean end of stream from a cut frame).
    [[nodiscard]] std::size_t buffered() const { return buffer_.size(); }
    [[nodiscard]] std::uint64_t framesDecoded() const { return frames_; }

  private:
    Status fail(DecodeError e);

    std::uint32_t max_payload_;
    std::vector<std::uint8_t> buffer_; // the current frame's bytes so far
    std::size_t want_ = kHeaderSize;   // bytes of the current frame needed before the next check
    Frame frame_;
    std::uint64_t frames_ = 0;
    DecodeError error_ = DecodeError::BadMagic;
    bool failed_ = false;
};

} // namespace fima::protocol::stream
