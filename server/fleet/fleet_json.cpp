#include "server/fleet/fleet_json.hpp"

#include "core/detect/detection.hpp"

namespace fima::fleet {

std::string jsonNodeTopic(std::string_view node) {
    std::string t(kJsonTopicRoot);
    t += '/';
    t += node;
    t += "/status";
    return t;
}

std::string jsonCameraTopic(std::string_view node, std::string_view camera, std::string_view leaf) {
    std::string t(kJsonTopicRoot);
    t += '/';
    t += node;
    t += '/';
    t += camera;
    t += '/';
    t += leaf;
    return t;
}

nlohmann::json jsonNodeStatus(const NodeInfo& info, const ReaderSnapshot& s,
                              const std::vector<std::string>& camera_ids) {
    return {{"state", "online"},
            {"version", info.version},
            {"uptime_s", s.uptime_s},
            {"store_fault", s.store_fault},
            {"store_state", s.store_state},
            {"clock", s.clock},
            {"cameras", camera_ids}};
}

std::string jsonOffline() { return nlohmann::json{{"state", "offline"}}.dump(); }

nlohmann::json jsonCameraStatus(std::string_view camera_id, const CameraSnapshot& st) {
    const protocol::ReaderCounters& c = st.counters;
    return {{"camera", camera_id},
            {"number", st.number},
            {"ready", st.ready},
            {"fault", st.fault},
            {"finished", st.finished},
            {"light_on", st.light_on},
            {"faults",
             {{"camera", st.camera_fault},
              {"image_degraded", st.image_degraded},
              {"light", st.light_fault},
              {"calibration_mismatch", st.calibration_mismatch},
              {"pose_unavailable", st.pose_unavailable}}},
            {"counters",
             {{"results", std::uint64_t{c.reads} + c.no_reads},
              {"reads", c.reads},
              {"no_reads", c.no_reads},
              {"dropped", c.dropped_frames},
              {"skipped", c.skipped_frames},
              {"results_per_s", c.fps},
              {"read_ratio", st.read_ratio},
              {"latency_ms_p50", c.latency_ms_p50},
              {"latency_ms_p99", c.latency_ms_p99}}}};
}

nlohmann::json jsonResult(std::string_view camera_id, const CameraResult& latest) {
    const protocol::ReaderResult& r = latest.result;
    const auto read_by = static_cast<int>(r.read_by) > static_cast<int>(detect::ReadBy::RegistrySymbol)
                             ? std::string_view("unknown")
                             : detect::readByName(static_cast<detect::ReadBy>(r.read_by));
    return {{"camera", camera_id},
            {"sequence", r.sequence},
            {"capture_time_ms", r.capture_time_ms},
            {"state", latest.state},
            {"payload", r.payload},
            {"read_by", read_by},
            {"id_top_right", r.id_top_right},
            {"id_bottom_left", r.id_bottom_left},
            {"pose",
             {{"valid", r.pose_valid},
              {"status", protocol::poseStatusName(r.pose_status)},
              {"ambiguous", r.pose_ambiguous},
              {"x_mm", r.x_mm},
              {"y_mm", r.y_mm},
              {"z_mm", r.z_mm},
              {"roll_deg", r.roll_deg},
              {"pitch_deg", r.pitch_deg},
              {"yaw_deg", r.yaw_deg},
              {"sd_mm", {r.sd_x_mm, r.sd_y_mm, r.sd_z_mm}},
              {"sd_deg", {r.sd_rx_deg, r.sd_ry_deg, r.sd_rz_deg}},
              {"rms_px", r.rms_px}}},
            {"docking",
             {{"valid", r.docking_valid},
              {"x_mm", r.dock_x_mm},
              {"y_mm", r.dock_y_mm},
              {"theta_deg", r.dock_theta_deg},
              {"sd", {{"x_mm", r.dock_sd_x_mm}, {"y_mm", r.dock_sd_y_mm}, {"theta_deg", r.dock_sd_theta_deg}}}}},
            {"latency_ms", r.latency_ms}};
}

} // namespace fima::fleet
