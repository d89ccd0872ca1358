// Where frames come from: a small interface with one backend per kind of source (libcamera's
// shape): a V4L2 camera, a replay of a video file or image folder, and the simulated IR camera.
// Tests and demos run without hardware.
// Thread-safety: thread-bound. One capture thread opens, reads and closes a source; settings
// changes from other threads go through the owner of that thread.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <sstream>
#include <string>

#include "core/common/expected.hpp"
#include "server/camera/frame.hpp"

namespace fima::server {

// Controls a source may offer; a field left empty is not changed (or not supported).
struct CameraSettings {
    std::optional<int> width;
    std::optional<int> height;
    std::optional<double> fps;
    std::optional<double> exposure_us;
    std::optional<double> gain;    // driver units (V4L2: the device's own range)
    std::optional<double> gain_db; // analogue gain in dB (amplitude x 10^(dB/20)); setting camera.gain_db
};

// "640x480 at 30 fps" (the rate as short as it is exact: 29.97, 30), for messages.
[[nodiscard]] inline std::string describeFormat(int width, int height, double fps) {
    std::ostringstream out;
    out << width << "x" << height << " at " << fps << " fps";
    return out.str();
}

enum class GrabStatus {
    Ok,          // `frame` holds the next frame
    Timeout,     // nothing arrived within the timeout; try again
    EndOfStream, // a finite source (replay) has no more frames, after delivering some
    Lost,        // the device went away, failed or yields nothing: close, then open again to recover
};

struct GrabResult {
    GrabStatus status = GrabStatus::Timeout;
    Frame frame;
    // For Lost: what happened (then the frames skipped on the way, if any); otherwise the frames
    // skipped on the way, each named with why ("skipped frame-000003.png: ..."), or empty.
    std::string error;
    std::uint32_t skipped = 0; // frames skipped on the way (corrupt, truncated), named in `error`
};

// The frames one grab skipped, for GrabResult: the first kNamed named, the rest counted.
struct SkippedFrames {
    static constexpr std::uint32_t kNamed = 3;
    std::string text;
    std::uint32_t count = 0;
    void add(const std::string& what) {
        if (count++ < kNamed) text += (text.empty() ? "" : "; ") + what;
    }
    [[nodiscard]] std::string describe() const {
        return count > kNamed ? text + "; and " + std::to_string(count - kNamed) + " more" : text;
    }
};

class FrameSource {
  public:
    virtual ~FrameSource() = default;
    FrameSource() = default;
    FrameSource(const FrameSource&) = delete;
    FrameSource& operator=(const FrameSource&) = delete;
    FrameSource(FrameSource&&) = delete;
    FrameSource& operator=(FrameSource&&) = delete;

    // A stable name for logs and results (device path, folder, "simulated").
    [[nodiscard]] virtual std::string id() const = 0;
    // Starts streaming. Errors say what is missing (no device, no permission, unsupported format).
    [[nodiscard]] virtual Status open() = 0;
    virtual void close() = 0;
    [[nodiscard]] virtual bool isOpen() const = 0;
    // Waits up to `timeout` for the next frame.
    [[nodiscard]] virtual GrabResult grab(std::chrono::milliseconds timeout) = 0;
    // Applies what it supports of `settings`; errors name the first control refused and why.
    [[nodiscard]] virtual Status apply(const CameraSettings& settings) = 0;
    // The settings in effect (what the device actually took, which may differ from what was asked).
    [[nodiscard]] virtual CameraSettings current() const = 0;
};

} // namespace fima::server
