#include "core/pose/docking.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>

namespace fima::pose {
namespace {

constexpr double kMaxPositionMm = 100000;

// Columns: the camera's x, y, z axes in the robot base frame, for the nominal forward-looking camera.
const cv::Matx33d kBaseFromNominalCamera(0, 0, 1,  //
                                         -1, 0, 0, //
                                         0, -1, 0);
// Columns: the docked robot's x, y, z axes in the pattern frame (facing the pattern, upright).
const cv::Matx33d kPatternFromNominalTarget(0, -1, 0, //
                                            0, 0, 1,  //
                                            -1, 0, 0);

Expected<double> number(const nlohmann::json& j, const char* key, double fallback, double limit,
                        const std::string& where) {
    if (!j.contains(key)) return fallback;
    const auto& v = j.at(key);
    if (!v.is_number() || !std::isfinite(v.get<double>()) || std::abs(v.get<double>()) > limit) {
        return invalidArgument(where + "." + key + ": expected a number within +-" + std::to_string(limit));
    }
    return v.get<double>();
}

Expected<cv::Vec3d> vec3(const nlohmann::json& j, const char* key, const cv::Vec3d& fallback,
                         const std::string& where) {
    if (!j.contains(key)) return fallback;
    const auto& v = j.at(key);
    if (!v.is_array() || v.size() != 3) return invalidArgument(where + "." + key + ": expected [x, y, z] in mm");
    cv::Vec3d out;
    for (int i = 0; i < 3; ++i) {
        const auto& e = v.at(static_cast<std::size_t>(i));
        if (!e.is_number() || !std::isfinite(e.get<double>()) || std::abs(e.get<double>()) > kMaxPositionMm) {
            return invalidArgument(where + "." + key + ": expected finite numbers within +-100000 mm");
        }
        out[i] = e.get<double>();
    }
    return out;
}

Status checkObject(const nlohmann::json& j, const std::string& where) {
    if (!j.is_object()) return invalidArgument(where + ": expected an object");
    return Done{};
}

} // namespace

RigidTransform baseFromCamera(const CameraMounting& m) {
    return {rotationFromEuler(m.orientation_deg) * kBaseFromNominalCamera, m.position_mm};
}

RigidTransform patternFromTarget(const DockingTarget& t) {
    return {kPatternFromNominalTarget * rotationFromEuler({0, 0, t.yaw_deg}), t.offset_mm};
}

DockingOutput dockingOutput(const RigidTransform& camera_from_pattern, const DockingGeometry& geometry) {
    DockingOutput out;
    out.base_from_target = baseFromCamera(geometry.camera) * camera_from_pattern * patternFromTarget(geometry.target);
    const cv::Matx33d& r = out.base_from_target.rotation;
    out.x_mm = out.base_from_target.translation[0];
    out.y_mm = out.base_from_target.translation[1];
    out.z_mm = out.base_from_target.translation[2];
    out.theta_deg = std::atan2(r(1, 0), r(0, 0)) * kDeg;
    out.tilt_deg = std::acos(std::clamp(r(2, 2), -1.0, 1.0)) * kDeg;
    return out;
}

DockingOutput dockingOutput(const PoseEstimate& estimate, const DockingGeometry& geometry) {
    DockingOutput out = dockingOutput(estimate.camera_from_target, geometry);
    // First-order propagation of the pose covariance (order: rotation vector about the camera axes
    // in rad, applied as R <- exp([w]x) R as in the refinement; translation in mm) through the
    // docking transform, by central differences.
    cv::Matx<double, 3, 6> j;
    for (int c = 0; c < 6; ++c) {
        const double h = c < 3 ? 1e-6 : 1e-4;
        DockingOutput side[2];
        for (int k = 0; k < 2; ++k) {
            RigidTransform p = estimate.camera_from_target;
            const double d = k == 0 ? h : -h;
            if (c < 3) {
                cv::Vec3d w(0, 0, 0);
                w[c] = d;
                cv::Matx33d r;
                cv::Rodrigues(w, r);
                p.rotation = r * p.rotation;
            } else {
                p.translation[c - 3] += d;
            }
            side[k] = dockingOutput(p, geometry);
        }
        double dtheta = side[0].theta_deg - side[1].theta_deg;
        dtheta -= 360.0 * std::round(dtheta / 360.0); // across +-180
        j(0, c) = (side[0].x_mm - side[1].x_mm) / (2 * h);
        j(1, c) = (side[0].y_mm - side[1].y_mm) / (2 * h);
        j(2, c) = dtheta / (2 * h);
    }
    const cv::Matx33d cov = j * estimate.covariance * j.t();
    out.x_sd_mm = std::sqrt(std::max(0.0, cov(0, 0)));
    out.y_sd_mm = std::sqrt(std::max(0.0, cov(1, 1)));
    out.theta_sd_deg = std::sqrt(std::max(0.0, cov(2, 2)));
    return out;
}

bool withinLimits(const DockingOutput& d, const DockingLimits& limits) {
    return d.x_sd_mm <= limits.max_x_sd_mm && d.y_sd_mm <= limits.max_y_sd_mm &&
           d.theta_sd_deg <= limits.max_theta_sd_deg && std::isfinite(d.x_mm) && std::isfinite(d.y_mm) &&
           std::isfinite(d.theta_deg);
}

nlohmann::json toJson(const DockingGeometry& g) {
    const auto& c = g.camera;
    return {
        {"camera",
         {{"position_mm", {c.position_mm[0], c.position_mm[1], c.position_mm[2]}},
          {"orientation_deg",
           {{"roll", c.orientation_deg.roll}, {"pitch", c.orientation_deg.pitch}, {"yaw", c.orientation_deg.yaw}}}}},
        {"target",
         {{"offset_mm", {g.target.offset_mm[0], g.target.offset_mm[1], g.target.offset_mm[2]}},
          {"yaw_deg", g.target.yaw_deg}}}};
}

Expected<DockingGeometry> dockingGeometryFromJson(const nlohmann::json& j) {
    if (auto s = checkObject(j, "docking"); !s) return s.error();
    DockingGeometry g;
    if (j.contains("camera")) {
        const auto& c = j.at("camera");
        if (auto s = checkObject(c, "docking.camera"); !s) return s.error();
        auto pos = vec3(c, "position_mm", g.camera.position_mm, "docking.camera");
        if (!pos) return pos.error();
        g.camera.position_mm = *pos;
        if (c.contains("orientation_deg")) {
            const auto& o = c.at("orientation_deg");
            if (auto s = checkObject(o, "docking.camera.orientation_deg"); !s) return s.error();
            const std::string w = "docking.camera.orientation_deg";
            auto roll = number(o, "roll", 0, 180, w), pitch = number(o, "pitch", 0, 90, w),
                 yaw = number(o, "yaw", 0, 180, w);
            if (!roll) return roll.error();
            if (!pitch) return pitch.error();
            if (!yaw) return yaw.error();
            g.camera.orientation_deg = {*roll, *pitch, *yaw};
        }
    }
    if (j.contains("target")) {
        const auto& t = j.at("target");
        if (auto s = checkObject(t, "docking.target"); !s) return s.error();
        auto off = vec3(t, "offset_mm", g.target.offset_mm, "docking.target");
        if (!off) return off.error();
        g.target.offset_mm = *off;
        auto yaw = number(t, "yaw_deg", 0, 180, "docking.target");
        if (!yaw) return yaw.error();
        g.target.yaw_deg = *yaw;
    }
    return g;
}

} // namespace fima::pose
