#include "core/detect/detection_json.hpp"

namespace fima::detect {
namespace {

nlohmann::json cornersJson(const Corners& c) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& p : c)
        a.push_back({p.x, p.y});
    return a;
}

nlohmann::json arucoJson(const ArucoDetection& a) {
    return {{"id", a.id},
            {"corners", cornersJson(a.corners)},
            {"hamming", a.hamming},
            {"margin_bits", a.margin_bits},
            {"decode_margin", a.decode_margin},
            {"contrast", a.contrast}};
}

nlohmann::json dmJson(const DataMatrixDetection& d) {
    return {{"text", d.text},
            {"corners", cornersJson(d.box)},
            {"symbol_size", d.symbol_size},
            {"finder_score", d.finder_score},
            {"contrast", d.contrast},
            {"joint", d.joint}};
}

} // namespace

nlohmann::json detectionsJson(const DetectionResult& result, DetectMode mode) {
    nlohmann::json out = nlohmann::json::array();
    switch (mode) {
    case DetectMode::Dah:
        for (const auto& p : result.patterns) {
            nlohmann::json sub = nlohmann::json::object();
            nlohmann::json found = nlohmann::json::array();
            auto add = [&](const char* name, const auto& part, auto toJson) {
                if (!part) return;
                sub[name] = toJson(*part);
                found.push_back(name);
            };
            add("dm_top_left", p.dm_top_left, dmJson);
            add("aruco_top_right", p.aruco_top_right, arucoJson);
            add("dm_bottom_right", p.dm_bottom_right, dmJson);
            add("aruco_bottom_left", p.aruco_bottom_left, arucoJson);
            out.push_back({{"type", "dah"},
                           {"payload", p.payload},
                           {"read_by", readByName(p.read_by)},
                           {"ids", {{"top_right", p.id_top_right}, {"bottom_left", p.id_bottom_left}}},
                           {"found", found},
                           {"corners", cornersJson(p.outer)},
                           {"layout_rms_px", p.layout_rms_px},
                           {"sub_markers", sub}});
        }
        break;
    case DetectMode::Aruco:
        for (const auto& a : result.arucos) {
            auto j = arucoJson(a);
            j["type"] = "aruco";
            out.push_back(j);
        }
        break;
    case DetectMode::DataMatrix:
    case DetectMode::DataMatrixBox:
        for (const auto& d : result.data_matrices) {
            auto j = dmJson(d);
            j["type"] = d.has_box ? "dmbox" : "dm";
            out.push_back(j);
        }
        break;
    }
    return out;
}

nlohmann::json timesJson(const StageTimes& t) {
    return {
        {"preprocess", t.preprocess_ms},
        {"contours", t.contours_ms},
        {"refine", t.refine_ms},
        {"decode", t.decode_ms},
        {"combine", t.combine_ms},
        {"total", t.total_ms},
        {"read_paths",
         {{"registry", t.registry_ms}, {"joint", t.joint_ms}, {"guided", t.guided_ms}, {"outlines", t.outline_ms}}}};
}

} // namespace fima::detect
