// From the pattern's pose in the camera frame to what the AMR's chassis needs: the docking target
// in the robot's base frame, as planar (x, y, theta). Frames and signs (docs/pose.md):
//   robot base (REP-103): x forward, y left, z up; origin on the floor under the robot's centre.
//   camera (OpenCV): x right in the image, y down, z along the optical axis.
//   pattern (marker): x right, y up, z out of the printed face (towards the robot).
//   docking target: where the robot base frame must be when docked (x along the docked heading).
// Thread-safety: pure functions over value types; reentrant.
#pragma once

#include "core/common/expected.hpp"
#include "core/pose/pose.hpp"

#include <nlohmann/json_fwd.hpp>

namespace fima::pose {

// The camera's mounting on the robot: its optical centre in the base frame (mm) and its
// orientation relative to the nominal one (optical axis along robot +x, image right along robot
// -y, image down along robot -z): R = Rz(yaw) Ry(pitch) Rx(roll) * nominal. Positive pitch looks
// down, positive yaw looks left.
struct CameraMounting {
    cv::Vec3d position_mm{0, 0, 0};
    EulerDeg orientation_deg;
};

// The docking target in the pattern's frame: the robot's base origin when docked lies
// `offset_mm` from the pattern's centre (pattern frame: x right, y up, z out of the face; e.g. a
// pattern 300 mm above the floor with the robot docking 400 mm in front of it: {0, -300, 400}),
// the robot then facing the pattern, turned by `yaw_deg` (positive: to its left).
struct DockingTarget {
    cv::Vec3d offset_mm{0, 0, 0};
    double yaw_deg = 0;
};

struct DockingGeometry {
    CameraMounting camera;
    DockingTarget target;
};

[[nodiscard]] RigidTransform baseFromCamera(const CameraMounting& m);
[[nodiscard]] RigidTransform patternFromTarget(const DockingTarget& t);

struct DockingOutput {
    double x_mm = 0;      // target ahead of the robot (+) or behind (-)
    double y_mm = 0;      // target to the robot's left (+) or right (-)
    double theta_deg = 0; // turn that aligns the robot with the docked heading, positive = left (CCW)
    double z_mm = 0;      // target height in the base frame (0 when the mounting is right)
    double tilt_deg = 0;  // angle between the target's up and the robot's up (0 when right)
    // Standard deviations of x, y and theta from the pose's covariance (first order); 0 when made
    // from a transform alone.
    double x_sd_mm = 0, y_sd_mm = 0, theta_sd_deg = 0;
    RigidTransform base_from_target;
};

// When the docking output is valid (docs/pose.md "When a pose is valid"): its standard deviations
// within these, on top of the pose's own rule. The pattern's tilt reaches the docking output over
// the lever of the target's offset (a pitch error of 0.1 degree moves x by 0.5 mm at 300 mm below
// the pattern), so the docking output can be looser than the pose it comes from. The defaults
// keep every docking output of the infrared camera at 100-250 mm valid (`fima eval pose`) and put
// a valid one within 10 mm (x), 20 mm (y) and 3 degrees (theta as the pose's own rotation) at 4
// standard deviations: enough to steer by. Deciding "docked" takes a tighter limit on the reported deviations (the
// evaluation's controller stops only at 0.75 mm, 2.5 mm and 0.25 degree: 4 of them within 3 mm, 10 mm, 1 degree), as a
// PLC applies its own.
struct DockingLimits {
    double max_x_sd_mm = 2.5;
    double max_y_sd_mm = 5;
    double max_theta_sd_deg = 0.75;
};

// The docking output for a pattern seen at `camera_from_pattern`.
[[nodiscard]] DockingOutput dockingOutput(const RigidTransform& camera_from_pattern, const DockingGeometry& geometry);
// The same with its standard deviations, from the estimate's covariance.
[[nodiscard]] DockingOutput dockingOutput(const PoseEstimate& estimate, const DockingGeometry& geometry);
// Are `d`'s standard deviations within `limits` (and its values finite)?
[[nodiscard]] bool withinLimits(const DockingOutput& d, const DockingLimits& limits);

// JSON of the geometry, as the settings store it:
// {"camera":{"position_mm":[x,y,z],"orientation_deg":{"roll":..,"pitch":..,"yaw":..}},
//  "target":{"offset_mm":[x,y,z],"yaw_deg":..}}. Reading validates every field (finite numbers,
// |angles| <= 180, positions within 100 m) and fills what is missing with the defaults.
[[nodiscard]] nlohmann::json toJson(const DockingGeometry& g);
[[nodiscard]] Expected<DockingGeometry> dockingGeometryFromJson(const nlohmann::json& j);

} // namespace fima::pose
