// The degraded-image alarm (docs/pose.md "A degraded image"): says when the camera's frames have
// been too dark or too noisy to give valid poses for a while (a failed fill light, a fogged cover,
// the room light off for a visible-light camera, exposure and gain at their limits), and when they
// are good again. The reader raises its fault bit and logs an event on each change, as for a
// failed fill light.
// A frame is poor when it is too dark (its white below min_white with the exposure and gain at
// their limits: a camera without exposure control counts as at its limits), or when something
// marker-like is in view (a pattern read, or candidates found) and its contrast stands less than
// min_snr above its noise. The alarm rises once every frame for raise_after was poor (at least
// min_frames of them), and falls once every frame for clear_after was good. A frame with nothing
// marker-like in view and light enough is good: the camera sees; there is just nothing to read.
// A pattern far away whose pose is uncertain is no alarm: the image is fine, the distance is not.
// Defaults from `fima eval pose` (docs/pose.md): the infrared camera's frames have a
// contrast-to-noise ratio of 29 or more (5th percentile), a weak fill light's 10, heavy sensor
// noise's 7; a visible-light camera in the dark 3.4-4.5 and a dead fill light 3.3-4.1.
// Thread-safety: thread-bound (the reader's ordered results).
#pragma once

#include <chrono>
#include <optional>
#include <string>

#include "core/detect/image_quality.hpp"

namespace fima::server {

struct DegradedImageOptions {
    double min_white = 40; // grey levels
    double min_snr = 6;    // (white - black) / noise
    std::chrono::milliseconds raise_after{2000};
    std::chrono::milliseconds clear_after{2000};
    int min_frames = 5;
};

// What one frame says.
struct FrameEvidence {
    detect::ImageQuality quality;
    bool marker_in_view = false;   // a pattern read, or the detector's candidates
    bool exposure_at_limit = true; // auto-exposure wanted more than its limits allow (true: no control)
};

// Why a frame is poor, in words ("too dark: white 23 of at least 40"), or empty when it is good.
[[nodiscard]] std::string poorFrameReason(const FrameEvidence& frame, const DegradedImageOptions& options);

class DegradedImageMonitor {
  public:
    using Clock = std::chrono::steady_clock;
    explicit DegradedImageMonitor(DegradedImageOptions options = {}) : options_(options) {}

    // One frame at `now` (not decreasing). Returns the change, if this frame makes one: true
    // raised, false cleared.
    [[nodiscard]] std::optional<bool> update(const FrameEvidence& frame, Clock::time_point now);

    [[nodiscard]] bool degraded() const { return degraded_; }
    // The latest poor frame's reason (what the event says when the alarm rises).
    [[nodiscard]] const std::string& reason() const { return reason_; }

  private:
    DegradedImageOptions options_;
    bool degraded_ = false;
    std::optional<Clock::time_point> run_start_; // the first frame of the current run of poor (or good) frames
    int run_frames_ = 0;
    bool run_poor_ = false;
    std::string reason_;
};

} // namespace fima::server
