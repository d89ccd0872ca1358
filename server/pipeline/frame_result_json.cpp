#include "server/pipeline/frame_result_json.hpp"

#include "core/detect/detection_json.hpp"
#include "core/pose/pose_json.hpp"

namespace fima::server {

nlohmann::json frameResultJson(const FrameResult& r) {
    nlohmann::json poses = nlohmann::json::array();
    for (const auto& p : r.poses) {
        nlohmann::json j{{"payload", p.payload}, {"pose", pose::poseJson(p.pose)}};
        if (p.docking) {
            j["docking"] = pose::dockingJson(*p.docking);
            j["docking"]["valid"] = p.docking_valid;
        }
        poses.push_back(std::move(j));
    }
    return {{"stream", r.stream},
            {"sequence", r.sequence},
            {"source", r.frame.source_id},
            {"source_sequence", r.frame.source_sequence},
            {"capture_wall_ns", r.frame.wall_time_ns},
            {"state", frameStateName(r.state)},
            {"detections", detect::detectionsJson(r.detection, detect::DetectMode::Dah)},
            {"poses", std::move(poses)},
            {"latency_ms", r.latencyMs()},
            {"detect_ms", r.detectMs()},
            {"stage_ms", detect::timesJson(r.detection.times)}};
}

nlohmann::json deterministicPart(const nlohmann::json& j) {
    nlohmann::json out = nlohmann::json::object();
    for (const char* key : {"state", "detections", "poses"}) {
        if (j.contains(key)) out[key] = j.at(key);
    }
    return out;
}

} // namespace fima::server
