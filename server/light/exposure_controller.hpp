// The exposure and fill-light control loop, as a pure function: what the last frame measured
// (the contrast of the sub-markers found in it, or its grey level where nothing was found) and
// the settings that frame was taken with, in; the settings for the next frames, out.
//
// The image scales with exposure x brightness (the light dominates the ambient at docking range),
// so the controller works on that product u in log space: it corrects `damping` of the log error
// per frame (damping < 1: it approaches from one side, no overshoot), at most `max_step` times up
// or down, and leaves the settings alone inside a dead band (no hunting on noise). Because each
// step starts from the settings of the frame measured, not the latest ones sent, frames still in
// flight with older settings (V4L2 applies controls a frame or two late) do not wind it up.
// u is then shared out: brightness first while the exposure sits at its minimum (short
// exposures: no motion blur), then exposure up to its maximum; going down the other way round.
// A frame with more than `max_saturated_share` of its pixels at 255 is brought down whatever
// its contrast says (clipped whites make the contrast look low).
// Thread-safety: pure functions; reentrant.
#pragma once

#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "core/common/expected.hpp"
#include "core/detect/detection.hpp"

namespace fima::server {

struct ExposureSettings {
    double exposure_us = 1000;
    double brightness = 1.0; // fill light, 0..1
};

struct ExposureMeasurement {
    std::optional<double> contrast; // mean white-minus-black of the sub-markers found (grey levels)
    double level = 0;               // mean grey level of the frame (used where no contrast)
    double saturated_share = 0;     // share of pixels at 255
};

struct ExposureControlOptions {
    double target_contrast = 110; // grey levels: the detector's sweet spot, whites well below 255
    double contrast_band = 0.2;   // dead band: no change within target x (1 +- band)
    double target_level = 80;     // mean grey wanted while no pattern is found
    double level_band = 0.25;
    double max_saturated_share = 0.02;
    double damping = 0.6;  // share of the log error corrected per frame (0..1]
    double max_step = 3.0; // largest change of exposure x brightness per frame
    double min_exposure_us = 50;
    double max_exposure_us = 4000; // motion blur at docking speed sets it
    double min_brightness = 0.05;
    double max_brightness = 1.0; // 1 with a GPIO (on/off) light: then only the exposure moves
};

struct ExposureDecision {
    ExposureSettings settings;
    bool changed = false;  // false: in the dead band (or pinned at a limit)
    bool at_limit = false; // wanted more (or less) than the limits allow
    std::string reason;    // "contrast 42 < 88", "saturated 7%", "in band", ...
};

// What a frame tells the controller: the mean contrast of every ArUco and Data Matrix the
// detector decoded in it (none: no contrast), the frame's mean grey and its share of pixels at
// 255 (both on every 4th pixel of every 4th row). An empty or non-8-bit frame measures level 0.
[[nodiscard]] ExposureMeasurement measureExposure(const cv::Mat& gray, const detect::DetectionResult& detections);

// Errors: a target, band, damping, step or limit that is not finite or out of order.
[[nodiscard]] Status validate(const ExposureControlOptions& options);

// The settings for the frames after one measured with `taken_with`. `options` must be valid.
[[nodiscard]] ExposureDecision nextExposure(const ExposureControlOptions& options, const ExposureSettings& taken_with,
                                            const ExposureMeasurement& measured);

} // namespace fima::server
