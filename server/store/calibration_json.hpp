// Checks a camera calibration's JSON before the store keeps it: the "fima-calibration/1" file of
// docs/calibration.md (image_size, camera_matrix, distortion, rms_px). The store keeps the text
// as given, so the pose code reads the same file the calibration tool wrote.
// Until core/calib (fima::calib::calibrationFromJson) is part of fima::core, this checks the
// fields the store and the pose code rely on itself; it then becomes a call to that parser.
// Thread-safety: pure function; reentrant.
#pragma once

#include <string>

#include <nlohmann/json_fwd.hpp>

#include "core/common/expected.hpp"

namespace fima::server {

inline constexpr const char* kCalibrationFormat = "fima-calibration/1";

// Errors (InvalidArgument) name the field: not an object; "format" other than
// "fima-calibration/1"; image_size not {"width","height"} positive integers up to 16384;
// camera_matrix not 3x3 finite numbers [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy > 0 and the principal
// point inside the image; distortion not 4, 5, 8, 12 or 14 finite numbers; rms_px not a finite
// number >= 0.
[[nodiscard]] Status validateCalibrationJson(const nlohmann::json& calibration);

// A stored calibration in brief, as the web API and `fima config calibration list` show it: what
// the pose code would read from it (core/calib's parser), or why it cannot be used.
struct CalibrationSummary {
    bool usable = false;
    std::string problem; // why not, when not usable
    int width = 0, height = 0;
    double fx = 0, fy = 0, rms_px = 0;
};
[[nodiscard]] CalibrationSummary summarizeCalibration(const nlohmann::json& calibration);
// "1280x720 px, fx 1000.0, rms 0.210 px", or "unusable: <why>".
[[nodiscard]] std::string describe(const CalibrationSummary& summary);

} // namespace fima::server
