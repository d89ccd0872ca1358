// The Modbus TCP register map (docs/modbus.md): a reader result to registers and back, and the
// rules for what a client may read and write. Pure functions; the libmodbus server in server/
// serves these images.
//
// - Result block, addresses 0..kResultRegisters-1: input registers (FC04), mirrored read-only in
//   holding registers (FC03) at the same addresses for PLCs that cannot read the input range.
// - Control block, holding registers kControlStart..kControlEnd-1: the only writable registers
//   (FC06, FC16), readable too.
// - 32- and 64-bit values: two's complement, the most significant word at the lower address
//   ("big-endian word order", ABCD), the usual order of Siemens, Rockwell and CODESYS PLCs.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "protocol/reader_result.hpp"

namespace fima::protocol::modbus {

// 2: registers 77-78 (skipped frames) and status bit 11 (finished) added; 0-76 as in version 1.
// 3: registers 79-91 (pose status, deviations, image) and status bit 12 (image degraded).
// 4: registers 92-96 (the reader's millisecond counter, the result's age, the clock's state).
// 5: the reserved control registers 100 (trigger) and 103 (profile) take 0 only: a 1 written to
//    them (version 4 accepted it and did nothing) is refused with exception 03.
inline constexpr std::uint16_t kMapVersion = 5;

// Result block addresses (0-based PDU addresses; PLC register numbers are these + 30001 for input
// registers and + 40001 for holding registers).
enum Register : std::uint16_t {
    kStatus = 0,         // status bits (below)
    kMapVersionReg = 1,  // kMapVersion
    kSequence = 2,       // uint32: result number
    kCaptureTime = 4,    // uint64: capture time, ms since the Unix epoch (4 registers)
    kFrameNumber = 8,    // uint32: the camera's frame counter
    kPoseX = 10,         // int32, 0.01 mm: the pattern in the camera frame
    kPoseY = 12,         // int32, 0.01 mm
    kPoseZ = 14,         // int32, 0.01 mm
    kRoll = 16,          // int32, 0.001 degree
    kPitch = 18,         // int32, 0.001 degree
    kYaw = 20,           // int32, 0.001 degree
    kDockX = 22,         // int32, 0.01 mm: the docking target in the robot base frame
    kDockY = 24,         // int32, 0.01 mm
    kDockTheta = 26,     // int32, 0.001 degree
    kRms = 28,           // uint16, 0.001 px (65535 = 65.535 px or more)
    kSubmarkerMask = 29, // bits 0-3: TL DM, TR ArUco, BR DM, BL ArUco found
    kIdTopRight = 30,    // uint16, 65535 = none
    kIdBottomLeft = 31,  // uint16, 65535 = none
    kReadBy = 32,        // ReadBy (0 none, 1 DM + ArUco, 2 DM with box, 3 ids + registry, 4 tracked)
    kPayloadLength = 33, // bytes of the payload (may exceed what the block holds: see kPayloadTruncated)
    kPayload = 34,       // kPayloadRegisters registers, two bytes each, first byte in the high byte
    kReads = 66,         // uint32: frames with a pattern read since start
    kNoReads = 68,       // uint32: frames without
    kDroppedFrames = 70, // uint32: frames dropped by the pipeline (overload)
    kFps = 72,           // uint16, 0.1 frame/s: results per second
    kLatencyP50 = 73,    // uint16, 0.1 ms: capture to result, median of the last results
    kLatencyP99 = 74,    // uint16, 0.1 ms: 99th percentile
    kUptime = 75,        // uint32, s
    kSkippedFrames = 77, // uint32: camera frames skipped as corrupt since start (map version 2)
    // Map version 3: why the pose is valid or not, and its uncertainty (docs/pose.md).
    kPoseStatus = 79,  // uint16: 0 valid, else the refusal (protocol::PoseStatusCode); 255 no pose attempted
    kCorners = 80,     // uint16: corners used
    kSdX = 81,         // uint16, 0.01 mm: standard deviation of the pose's x (also y 82, z 83)
    kSdRx = 84,        // uint16, 0.001 degree: of its rotation about the camera x axis (also y 85, z 86)
    kDockSdX = 87,     // uint16, 0.01 mm: of the docking x (also y 88)
    kDockSdTheta = 89, // uint16, 0.001 degree: of the docking theta
    kImageWhite = 90,  // uint16, grey level: the latest frame's white (98th percentile)
    kImageNoise = 91,  // uint16, 0.01 grey level: its sensor noise
    // Map version 4: how current the result is, at the moment of each read (stampRead).
    kReaderMs = 92,  // uint32: the reader's monotonic clock, ms (free-running, wraps after 49.7 days)
    kResultAge = 94, // uint32, ms: the result's capture to this read (kAgeUnknown: unknown)
    kClockSync = 96, // uint16: the wall clock (capture time) 0 unknown, 1 synchronised, 2 not (ClockSync)
    kResultRegisters = 97,
};
inline constexpr std::uint16_t kPayloadRegisters = 32;
inline constexpr std::size_t kPayloadBytes = 2 * std::size_t{kPayloadRegisters};

// Control block (holding registers, writable).
enum ControlRegister : std::uint16_t {
    kControlStart = 100,
    kTrigger = 100,     // reserved for a triggered mode (not in this version): 0 only, reads 0
    kAcknowledge = 101, // write the low 16 bits of the result sequence: clears "result available"
    kLight = 102,       // 0 off, 1 on
    kProfile = 103,     // reserved for settings profiles (not in this version): 0 only, reads 0
    kControlEnd = 104,
};

enum StatusBit : std::uint16_t {
    kReady = 1U << 0,           // the reader runs and its camera delivers frames
    kPatternSeen = 1U << 1,     // the latest result holds a pattern
    kPoseValid = 1U << 2,       // ... with a valid pose
    kResultAvailable = 1U << 3, // a result newer than the last acknowledged one
    kOverrun = 1U << 4,         // a result was replaced before it was acknowledged
    kFault = 1U << 5,           // camera lost, store unwritable, or another fault (see the log)
    kDockingValid = 1U << 6,    // the docking registers hold a value (pose valid and geometry set)
    kLightOn = 1U << 7,
    kTriggeredMode = 1U << 8,    // reserved: always 0 (no triggered mode in this version)
    kPayloadTruncated = 1U << 9, // the payload is longer than the block's 64 bytes
    kPoseAmbiguous = 1U << 10,   // the planar ambiguity was close (docs/pose.md)
    kFinished = 1U << 11,        // a replay without --loop reached its end: no more results (version 2)
    kImageDegraded = 1U << 12,   // the image is too dark or too noisy for valid poses; fault set too (version 3)
};

// What the server knows beside the result.
struct ServerFlags {
    bool ready = false;
    bool fault = false;
    bool light_on = false;
    bool result_available = false;
    bool overrun = false;
    bool finished = false; // the source ended on purpose (a replay's end): kFinished
    bool image_degraded = false;
};

using ResultImage = std::array<std::uint16_t, kResultRegisters>;
using ControlImage = std::array<std::uint16_t, kControlEnd - kControlStart>;

[[nodiscard]] ResultImage encode(const ReaderResult& result, const ReaderCounters& counters, const ServerFlags& flags);

// The registers that change with every read (92-96): `now_mono_ms` on the reader's monotonic
// clock, the age of the result captured at `capture_mono_ms` (0: unknown) and the clock's state.
void stampRead(ResultImage& image, MonotonicMs now_mono_ms, MonotonicMs capture_mono_ms, ClockSync clock);

// The result block read back (the inverse of encode, at the registers' resolution).
struct DecodedResult {
    std::uint16_t status = 0;
    std::uint16_t map_version = 0;
    std::uint32_t reader_ms = 0; // registers 92-93
    std::uint32_t age_ms = 0;    // 94-95
    ClockSync clock = ClockSync::Unknown;
    ReaderResult result;
    ReaderCounters counters;
};
[[nodiscard]] DecodedResult decode(std::span<const std::uint16_t, kResultRegisters> registers);

// Modbus exception codes the map uses.
enum class Exception : std::uint8_t {
    IllegalFunction = 0x01,
    IllegalDataAddress = 0x02,
    IllegalDataValue = 0x03,
};

// Which registers a request touches, as the server sees it after decoding the PDU.
enum class Access : std::uint8_t { ReadInput, ReadHolding, WriteHolding };

// Checks a request for `count` registers from `address`: nothing when the map allows it, else the
// exception to answer. Reads must lie wholly within one block; writes wholly within the control
// block.
[[nodiscard]] std::optional<Exception> checkAccess(Access access, std::uint16_t address, std::uint16_t count);

// Checks the values of a write to the control block (after checkAccess allowed it).
[[nodiscard]] std::optional<Exception> checkControlValues(std::uint16_t address, std::span<const std::uint16_t> values);

// Checks a whole Modbus TCP request (MBAP header + PDU, as cutFrame cuts it): function code,
// lengths, addresses and written values. Nothing = serve it; else the exception to reply with.
// Malformed requests (a PDU longer or shorter than its function's, a byte count that disagrees,
// an MBAP length other than the ADU's) are IllegalDataValue; unknown functions and sub-functions
// IllegalFunction. FC08 sub-function 0 and FC43/14 pass: localReply answers them.
[[nodiscard]] std::optional<Exception> checkRequest(std::span<const std::uint8_t> adu);

// Modbus TCP framing (Modbus Messaging on TCP/IP, 4.2): a request is the 7-byte MBAP header then
// length - 1 PDU bytes, where length (bytes 4-5) counts the unit id and the PDU (2..254). The
// framing follows the length field alone, never the function code, so a request the map refuses
// (an unknown function, a PDU of the wrong size) still leaves the next one where it starts.
inline constexpr std::size_t kMbapHeader = 7;
inline constexpr std::size_t kMaxAdu = 260; // 6 + 254
struct Cut {
    enum class Status : std::uint8_t {
        Incomplete, // fewer bytes than the header or its length says: wait for more
        Frame,      // the first `size` bytes are one request
        Invalid,    // a length outside 2..254: not Modbus TCP, and nothing says where the next frame starts
    };
    Status status = Status::Incomplete;
    std::size_t size = 0;
};
[[nodiscard]] Cut cutFrame(std::span<const std::uint8_t> buffered);

// What FC43/14 (read device identification) reports: the basic objects 0-2.
struct DeviceIdentity {
    std::string vendor = "FiMa-Reader project"; // object 0 VendorName
    std::string product_code = "fima-reader";   // object 1 ProductCode
    std::string revision;                       // object 2 MajorMinorRevision, e.g. "0.1.0"
};

// The reply PDU for a request that checkRequest passed and that the server answers itself rather
// than libmodbus (libmodbus has neither): FC08 sub-function 0 (return query data: the request's
// PDU echoed) and FC43 MEI 14 (read device identification, basic level, stream and individual
// access; conformity level 0x81). Nothing for the other functions. An FC43 request for an object
// the device does not have (individual access to an id above 2) gets IllegalDataAddress.
struct LocalReply {
    std::vector<std::uint8_t> pdu;      // empty: an exception (below) or not a local function
    std::optional<Exception> exception; // answer this instead
};
[[nodiscard]] LocalReply localReply(std::span<const std::uint8_t> adu, const DeviceIdentity& identity);

} // namespace fima::protocol::modbus
