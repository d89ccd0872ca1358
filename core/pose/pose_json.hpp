// Pose estimates and docking outputs as JSON (fima detect --json, and later the HTTP API and the
// log). Units: mm and degrees; field meanings in docs/pose.md.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <nlohmann/json.hpp>

#include "core/pose/docking.hpp"
#include "core/pose/pose.hpp"

namespace fima::pose {

// {"status","valid","translation_mm":[x,y,z],"rotation_vector":[..],"euler_deg":{roll,pitch,yaw},
//  "rms_px","max_error_px","points","outliers","translation_sd_mm","rotation_sd_deg",
//  "ambiguous","alternative_rms_px","alternative_angle_deg","seed","iterations"}
[[nodiscard]] nlohmann::json poseJson(const PoseEstimate& estimate);

// {"x_mm","y_mm","theta_deg","z_mm","tilt_deg"}
[[nodiscard]] nlohmann::json dockingJson(const DockingOutput& docking);

} // namespace fima::pose
