// What the pipeline makes of one frame: the detections, the pose of each pattern read, the
// docking output, and the times of each step (the paper's frame-state table, with reasons).
// Thread-safety: a value type; published as shared_ptr<const FrameResult> and never changed after.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/detect/detection.hpp"
#include "core/detect/image_quality.hpp"
#include "core/pose/pose_stage.hpp"
#include "server/camera/camera_list.hpp"
#include "server/camera/frame.hpp"

namespace fima::server {

enum class FrameState {
    NoRead,    // no pattern read in the frame
    Read,      // a pattern read, but no valid pose (no calibration set, or the pose was rejected)
    ValidPose, // a pattern read with a valid pose
};
[[nodiscard]] std::string_view frameStateName(FrameState s);

using PatternPose = pose::PatternPose; // one per pattern read (core/pose/pose_stage.hpp)

// Which cameras a consumer takes, by number (1..kMaxCameras, docs/server.md "Several cameras").
class CameraSet {
  public:
    [[nodiscard]] static constexpr CameraSet all() { return CameraSet((1U << kMaxCameras) - 1); }
    [[nodiscard]] static constexpr CameraSet only(int camera) {
        return CameraSet(camera >= 1 && camera <= kMaxCameras ? 1U << (camera - 1) : 0U);
    }
    [[nodiscard]] static constexpr CameraSet fromBits(std::uint32_t bits) { return CameraSet(bits & all().bits_); }
    [[nodiscard]] constexpr bool contains(int camera) const {
        return camera >= 1 && camera <= kMaxCameras && (bits_ & (1U << (camera - 1))) != 0;
    }
    [[nodiscard]] constexpr bool empty() const { return bits_ == 0; }
    [[nodiscard]] constexpr std::uint32_t bits() const { return bits_; }
    constexpr bool operator==(const CameraSet&) const = default;

  private:
    constexpr explicit CameraSet(std::uint32_t bits) : bits_(bits) {}
    std::uint32_t bits_;
};

struct FrameResult {
    std::string stream;         // the pipeline stream: the camera's name
    int camera_number = 1;      // 1..kMaxCameras (the stream's StreamConfig::camera_number)
    std::uint64_t sequence = 0; // position in the stream (dropped frames leave gaps)
    Frame frame;                // the frame itself (pixels shared, read-only)
    detect::DetectionResult detection;
    detect::ImageQuality quality;   // of the frame (the degraded-image alarm's input)
    std::vector<PatternPose> poses; // one per pattern in detection.patterns, same order
    // The intrinsics the ordered stage posed this frame with (the stream's PoseConfig at that
    // moment), and the pattern side it assumed; empty: no intrinsics, no pose.
    std::optional<pose::CameraIntrinsics> camera;
    double pattern_size_mm = 0;
    FrameState state = FrameState::NoRead;
    // submitted: the frame entered the pipeline; detect_start/end: a worker ran the detector on
    // it; ordered: the frames before it were emitted and its ordered stage (pose, tracks) began;
    // emitted: the result went to the sink.
    SteadyClock::time_point submitted, detect_start, detect_end, ordered, emitted;

    // Capture to emission, and the detection alone, in milliseconds.
    [[nodiscard]] double latencyMs() const {
        return std::chrono::duration<double, std::milli>(emitted - frame.capture_time).count();
    }
    [[nodiscard]] double detectMs() const {
        return std::chrono::duration<double, std::milli>(detect_end - detect_start).count();
    }
};

// Where results go. Called in frame order per stream, one call at a time per stream (different
// streams may call concurrently). Must not block: the pipeline waits for it.
class ResultSink {
  public:
    virtual ~ResultSink() = default;
    ResultSink() = default;
    ResultSink(const ResultSink&) = delete;
    ResultSink& operator=(const ResultSink&) = delete;
    ResultSink(ResultSink&&) = delete;
    ResultSink& operator=(ResultSink&&) = delete;
    virtual void onResult(const std::shared_ptr<const FrameResult>& result) = 0;
};

} // namespace fima::server
