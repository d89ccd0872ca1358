#include "core/pose/pose_json.hpp"

#include <opencv2/calib3d.hpp>

namespace fima::pose {
namespace {

nlohmann::json vec(const cv::Vec3d& v) { return nlohmann::json::array({v[0], v[1], v[2]}); }

} // namespace

nlohmann::json poseJson(const PoseEstimate& e) {
    nlohmann::json j{{"status", statusName(e.status)}, {"valid", e.valid()}, {"points", e.points}};
    if (e.status == PoseStatus::TooFewPoints || e.status == PoseStatus::Degenerate ||
        e.status == PoseStatus::NotConverged) {
        return j; // no solution to report
    }
    cv::Vec3d rvec;
    cv::Rodrigues(e.camera_from_target.rotation, rvec);
    j["translation_mm"] = vec(e.camera_from_target.translation);
    j["rotation_vector"] = vec(rvec);
    j["euler_deg"] = {{"roll", e.euler.roll}, {"pitch", e.euler.pitch}, {"yaw", e.euler.yaw}};
    j["rms_px"] = e.rms_px;
    j["max_error_px"] = e.max_error_px;
    j["outliers"] = e.outliers;
    j["spread"] = e.spread;
    j["translation_sd_mm"] = vec(e.translation_sd);
    j["rotation_sd_deg"] = vec(e.rotation_sd_deg);
    j["ambiguous"] = e.ambiguous;
    if (e.alternative) {
        j["alternative_rms_px"] = e.alternative_rms_px;
        j["alternative_angle_deg"] = e.alternative_angle_deg;
    }
    j["seed"] = seedName(e.seed);
    j["iterations"] = e.iterations;
    return j;
}

nlohmann::json dockingJson(const DockingOutput& d) {
    return {
        {"x_mm", d.x_mm},         {"y_mm", d.y_mm},       {"theta_deg", d.theta_deg}, {"z_mm", d.z_mm},
        {"tilt_deg", d.tilt_deg}, {"x_sd_mm", d.x_sd_mm}, {"y_sd_mm", d.y_sd_mm},     {"theta_sd_deg", d.theta_sd_deg}};
}

} // namespace fima::pose
