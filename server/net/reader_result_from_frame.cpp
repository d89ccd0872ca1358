#include "server/net/reader_result_from_frame.hpp"

#include <algorithm>
#include <cmath>

#include "core/pose/pose.hpp"

namespace fima::server {
namespace {

bool allFinite(std::initializer_list<double> values) {
    for (double v : values)
        if (!std::isfinite(v)) return false;
    return true;
}

} // namespace

protocol::ReadBy readByOf(const detect::PatternDetection& pattern) {
    switch (pattern.read_by) {
    case detect::ReadBy::None:
        return protocol::ReadBy::None;
    case detect::ReadBy::DataMatrix:
        return protocol::ReadBy::DataMatrix;
    case detect::ReadBy::DataMatrixBox:
        return protocol::ReadBy::DataMatrixBox;
    case detect::ReadBy::IdsRegistry:
        return protocol::ReadBy::IdsRegistry;
    case detect::ReadBy::Tracked:
        return protocol::ReadBy::Tracked;
    case detect::ReadBy::JointDataMatrix:
        return protocol::ReadBy::JointDataMatrix;
    case detect::ReadBy::RegistrySymbol:
        return protocol::ReadBy::RegistrySymbol;
    }
    return protocol::ReadBy::None;
}

protocol::ReaderResult readerResultFromFrame(const FrameResult& result) {
    protocol::ReaderResult r;
    r.sequence = static_cast<std::uint32_t>(result.sequence);
    r.frame_number = static_cast<std::uint32_t>(result.frame.source_sequence);
    if (result.frame.wall_time_ns > 0)
        r.capture_time_ms = static_cast<std::uint64_t>(result.frame.wall_time_ns / 1'000'000);
    if (result.frame.capture_time.time_since_epoch().count() > 0)
        r.capture_mono_ms = protocol::monotonicMs(result.frame.capture_time);
    const double latency = result.latencyMs();
    if (std::isfinite(latency) && latency > 0) r.latency_ms = latency;
    r.image_white = result.quality.white;
    r.image_noise = result.quality.noise;

    if (result.detection.patterns.empty()) return r;
    const detect::PatternDetection& pattern = result.detection.patterns.front();
    r.pattern_seen = true;
    r.payload = pattern.payload;
    r.id_top_right = pattern.id_top_right;
    r.id_bottom_left = pattern.id_bottom_left;
    r.submarker_mask = static_cast<std::uint8_t>(pattern.found & 0x0FU);
    r.read_by = readByOf(pattern);

    if (result.poses.empty() || !result.camera) return r; // no intrinsics: no pose attempted
    const PatternPose& pp = result.poses.front();
    r.pose_status = static_cast<std::uint8_t>(pose::statusCode(pp.pose.status));
    r.corners = static_cast<std::uint8_t>(std::clamp(pp.pose.points, 0, 255));
    if (std::isfinite(pp.pose.rms_px) && pp.pose.rms_px >= 0) r.rms_px = pp.pose.rms_px;
    const auto sd = [](double v) { return std::isfinite(v) && v >= 0 ? v : 0.0; };
    r.sd_x_mm = sd(pp.pose.translation_sd[0]);
    r.sd_y_mm = sd(pp.pose.translation_sd[1]);
    r.sd_z_mm = sd(pp.pose.translation_sd[2]);
    r.sd_rx_deg = sd(pp.pose.rotation_sd_deg[0]);
    r.sd_ry_deg = sd(pp.pose.rotation_sd_deg[1]);
    r.sd_rz_deg = sd(pp.pose.rotation_sd_deg[2]);
    if (pp.docking) {
        r.dock_sd_x_mm = sd(pp.docking->x_sd_mm);
        r.dock_sd_y_mm = sd(pp.docking->y_sd_mm);
        r.dock_sd_theta_deg = sd(pp.docking->theta_sd_deg);
    }
    if (!pp.pose.valid()) return r;
    const cv::Vec3d& t = pp.pose.camera_from_target.translation;
    const pose::EulerDeg e = pose::eulerFromRotation(pp.pose.camera_from_target.rotation);
    if (!allFinite({t[0], t[1], t[2], e.roll, e.pitch, e.yaw})) return r;
    r.pose_valid = true;
    r.pose_ambiguous = pp.pose.ambiguous;
    r.x_mm = t[0];
    r.y_mm = t[1];
    r.z_mm = t[2];
    r.roll_deg = e.roll;
    r.pitch_deg = e.pitch;
    r.yaw_deg = e.yaw;

    if (!pp.docking || !pp.docking_valid || !allFinite({pp.docking->x_mm, pp.docking->y_mm, pp.docking->theta_deg}))
        return r;
    r.docking_valid = true;
    r.dock_x_mm = pp.docking->x_mm;
    r.dock_y_mm = pp.docking->y_mm;
    r.dock_theta_deg = pp.docking->theta_deg;
    return r;
}

} // namespace fima::server
