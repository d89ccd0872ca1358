// One result of the reader as the plant's machines receive it: flat, fixed units, no images.
// The server builds it from a frame's result; the Modbus register map and the binary stream both
// carry exactly these fields (docs/modbus.md, docs/protocol.md).
// Thread-safety: a value type.
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <string>
#include <string_view>

namespace fima::protocol {

// How the payload was read (the reading paths of docs/detector.md).
enum class ReadBy : std::uint8_t {
    None = 0,            // nothing read
    DataMatrix = 1,      // the paper's rule: a decoded Data Matrix and an ArUco of the pattern
    DataMatrixBox = 2,   // a decoded Data Matrix whose finder box was found, alone
    IdsRegistry = 3,     // both ArUco ids, matching exactly one registered payload
    Tracked = 4,         // continued from a track when only some sub-markers are visible
    JointDataMatrix = 5, // the two Data Matrix symbols read together (neither readable alone)
    RegistrySymbol = 6,  // a Data Matrix symbol matched with a registered payload's (none decodable)
};

// ReaderResult::pose_status values (docs/protocol.md §4.3, docs/modbus.md): core/pose's
// PoseStatus by number, and 255 when no pose was attempted (nothing read, no calibration).
enum PoseStatusCode : std::uint8_t {
    kPoseStatusValid = 0,
    kPoseStatusTooFewPoints = 1,
    kPoseStatusDegenerate = 2,
    kPoseStatusBehindCamera = 3,
    kPoseStatusHighError = 4,
    kPoseStatusNotConverged = 5,
    kPoseStatusUncertain = 6,
    kPoseStatusFewCorners = 7,
    kPoseStatusAmbiguous = 8,
    kPoseStatusTrackDisagrees = 9,
    kPoseStatusNone = 255,
};

// "valid", "too_few_points", ..., "track_disagrees" (core/pose's names), "none" for 255, "unknown"
// for a value a later version defines.
[[nodiscard]] constexpr std::string_view poseStatusName(std::uint8_t code) {
    constexpr std::array<std::string_view, 10> kNames{"valid",      "too_few_points", "degenerate", "behind_camera",
                                                      "high_error", "not_converged",  "uncertain",  "few_corners",
                                                      "ambiguous",  "track_disagrees"};
    if (code == kPoseStatusNone) return "none";
    return code < kNames.size() ? kNames[code] : "unknown";
}

// Whether the reader's wall clock (capture_time_ms) is synchronised, as its kernel says (the NTP
// state that systemd-timesyncd or chrony keep, docs/protocol.md "Clocks").
enum class ClockSync : std::uint8_t {
    Unknown = 0,         // the reader could not tell
    Synchronised = 1,    // an NTP client keeps the clock within its bounds
    NotSynchronised = 2, // free-running: capture times may be off by any amount
};

// "synchronised", "not_synchronised", "unknown" (the JSON of /api/status and `fima client --json`).
[[nodiscard]] constexpr std::string_view clockSyncName(ClockSync c) {
    switch (c) {
    case ClockSync::Synchronised:
        return "synchronised";
    case ClockSync::NotSynchronised:
        return "not_synchronised";
    case ClockSync::Unknown:
        break;
    }
    return "unknown";
}

// The reader's monotonic clock in ms (CLOCK_MONOTONIC: since its boot; no step moves it). Only
// differences between its readings mean anything.
using MonotonicMs = std::uint64_t;

// A steady_clock time (CLOCK_MONOTONIC on Linux) as MonotonicMs; now by default.
[[nodiscard]] inline MonotonicMs
monotonicMs(std::chrono::steady_clock::time_point t = std::chrono::steady_clock::now()) {
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(t.time_since_epoch()).count();
    return ms > 0 ? static_cast<MonotonicMs>(ms) : 0;
}

// A result's age as the stream (timing group) and Modbus (registers 94-95) carry it: from its
// capture at `capture_mono_ms` to `now_ms`, saturated below kAgeUnknown, 0 for a capture "after"
// now, kAgeUnknown when the capture time is unknown (0).
inline constexpr std::uint32_t kAgeUnknown = 0xFFFFFFFFU;
[[nodiscard]] constexpr std::uint32_t resultAgeMs(MonotonicMs capture_mono_ms, MonotonicMs now_ms) {
    if (capture_mono_ms == 0) return kAgeUnknown;
    if (now_ms <= capture_mono_ms) return 0;
    const MonotonicMs age = now_ms - capture_mono_ms;
    return age < kAgeUnknown ? static_cast<std::uint32_t>(age) : kAgeUnknown - 1;
}

struct ReaderResult {
    std::uint32_t sequence = 0;        // result number, counts every frame emitted
    std::uint64_t capture_time_ms = 0; // start of exposure, ms since the Unix epoch (UTC)
    MonotonicMs capture_mono_ms = 0;   // the same moment on the reader's monotonic clock (0: unknown)
    std::uint32_t frame_number = 0;    // the camera's own frame counter
    bool pattern_seen = false;
    bool pose_valid = false;
    bool docking_valid = false;
    bool pose_ambiguous = false;
    ReadBy read_by = ReadBy::None;
    std::string payload; // UTF-8, empty when nothing read
    std::int32_t id_top_right = -1;
    std::int32_t id_bottom_left = -1;
    std::uint8_t submarker_mask = 0; // bit 0 TL DM, 1 TR ArUco, 2 BR DM, 3 BL ArUco
    // Pattern in the camera frame (mm, degrees; R = Rz(yaw) Ry(pitch) Rx(roll), docs/pose.md).
    double x_mm = 0, y_mm = 0, z_mm = 0;
    double roll_deg = 0, pitch_deg = 0, yaw_deg = 0;
    // Docking target in the robot base frame (REP-103: x forward, y left, theta CCW).
    double dock_x_mm = 0, dock_y_mm = 0, dock_theta_deg = 0;
    double rms_px = 0;     // reprojection error of the pose
    double latency_ms = 0; // capture to result
    // Why the pose is valid or not (docs/pose.md "When a pose is valid"): 0 valid, else the rule
    // or step that refused it (kPoseStatusNone: no pose was attempted), and its uncertainty: the
    // corners used and the standard deviations, set whenever a pose was solved (valid or not),
    // so that a PLC can apply a tighter limit of its own.
    std::uint8_t pose_status = kPoseStatusNone;
    std::uint8_t corners = 0;
    double sd_x_mm = 0, sd_y_mm = 0, sd_z_mm = 0;                     // pattern position, along the camera axes
    double sd_rx_deg = 0, sd_ry_deg = 0, sd_rz_deg = 0;               // its rotation, about the camera axes
    double dock_sd_x_mm = 0, dock_sd_y_mm = 0, dock_sd_theta_deg = 0; // the docking output's (docking set)
    // The frame itself (core/detect/image_quality.hpp): its white (98th percentile, grey levels)
    // and its sensor noise (grey levels), what the degraded-image alarm watches.
    double image_white = 0, image_noise = 0;
};

// Counters the reader keeps beside its results.
struct ReaderCounters {
    std::uint32_t reads = 0;
    std::uint32_t no_reads = 0;
    std::uint32_t dropped_frames = 0;
    double fps = 0;
    double latency_ms_p50 = 0;
    double latency_ms_p99 = 0;
    std::uint32_t uptime_s = 0;
    // Frames the camera delivered that could not be used (a corrupt or truncated file of a replay,
    // a V4L2 buffer flagged as an error, an MJPEG frame that does not decode): skipped, counted
    // here since start, and each named in a warning event (docs/camera-and-light.md).
    std::uint32_t skipped_frames = 0;
};

} // namespace fima::protocol
