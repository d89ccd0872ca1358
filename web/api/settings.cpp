#include "web/api/settings.hpp"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "core/calib/calibration.hpp"
#include "core/marker/marker.hpp"
#include "core/pose/docking.hpp"
#include "server/store/settings.hpp"
#include "web/read_rate.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using server::SettingMap;

json settingJson(const server::SettingState& s) {
    const server::SettingSpec& spec = *s.spec;
    json j{{"key", spec.key},
           {"type", server::settingTypeName(spec.type)},
           {"value", s.value},
           {"default", spec.default_value},
           {"is_default", s.is_default},
           {"rule", server::describeRule(spec)},
           {"unit", spec.unit},
           {"description", spec.description},
           {"label", spec.label},
           {"group", server::settingGroup(spec.key)},
           {"group_label", server::settingGroupLabel(server::settingGroup(spec.key))},
           {"applies", server::settingApplyName(spec.apply)},
           {"per_camera", spec.per_camera}};
    if (spec.type == server::SettingType::Int || spec.type == server::SettingType::Double) {
        j["min"] = spec.min;
        j["max"] = spec.max;
    }
    if (spec.type == server::SettingType::Enum) j["allowed"] = spec.allowed;
    if (!s.problem.empty()) j["problem"] = s.problem;
    if (spec.secret) { // a credential: whether it is set, never its value (not even to an admin)
        j["secret"] = true;
        j["is_set"] = !s.is_default;
        j["value"] = "";
    }
    return j;
}

std::string sizeText(std::int64_t w, std::int64_t h) { return std::to_string(w) + "x" + std::to_string(h); }

// The smallest module a read needs at the docked position, in pixels at an image `w` px wide: the
// registered payloads' largest Data Matrix symbol on a pattern of pattern.size_mm (its modules the
// smallest), through the active calibration's focal length scaled to `w`, at the distance along
// the optical axis from the camera to the pattern when docked (docking.geometry). Under 2 px the
// modules stop decoding (docs/detector.md). Nothing to say without a registered payload, a
// calibration or a docking geometry that places the camera in front of the pattern.
std::optional<std::string> moduleWarning(const server::Store& store, const SettingMap& next,
                                         const calib::CameraCalibration& cal, std::int64_t w, std::int64_t h) {
    auto markers = store.markers();
    if (!markers || markers->empty() || cal.image_size.width <= 0) return std::nullopt;
    int symbol = 0;
    for (const auto& m : *markers)
        if (auto symbols = marker::dahDataMatrixSymbols(m.payload))
            symbol = std::max(symbol, (*symbols)[0].modules.size());
    if (symbol == 0) return std::nullopt;
    auto geometry = pose::dockingGeometryFromJson(server::valueIn(next, server::setting::kDockingGeometry));
    if (!geometry) return std::nullopt;
    const pose::RigidTransform camera_from_pattern =
        pose::baseFromCamera(geometry->camera).inverse() * pose::patternFromTarget(geometry->target).inverse();
    const double range_mm = camera_from_pattern.translation[2];
    if (!(range_mm > 10)) return std::nullopt; // no docking geometry set (the default puts the camera on the pattern)
    const double size_mm = server::valueIn(next, server::setting::kPatternSizeMm);
    const double module_mm = marker::dahDataMatrixModuleMm(size_mm, symbol);
    const double fx = cal.camera_matrix(0, 0) * static_cast<double>(w) / cal.image_size.width;
    const double px = fx * module_mm / range_mm;
    if (!(px < 2)) return std::nullopt;
    return fmt::format("at {} the registered patterns' Data Matrix modules ({:.2f} mm: {}x{} symbols on {:g} mm) "
                       "are {:.1f} px at the docking distance ({:.0f} mm): under 2 px they stop decoding",
                       sizeText(w, h), module_mm, symbol, symbol, size_mm, px, range_mm);
}

// Before storing: what a change costs that is physics, not a guess. An image size other than the
// active calibration's gives no pose at all (server/service/intrinsics.cpp refuses the
// calibration for it); one at which the registered patterns' modules are under 2 px at the
// docking distance stops the Data Matrix reads there. Changes that only might hurt are left to
// the read-rate watch.
std::vector<std::string> changeWarnings(const server::Store& store, const SettingMap& values, int camera) {
    std::vector<std::string> out;
    using server::setting::kCameraHeight;
    using server::setting::kCameraWidth;
    if (!server::holds(values, kCameraWidth) && !server::holds(values, kCameraHeight)) return out;
    auto now = store.settings(camera);
    if (!now) return out;
    SettingMap next = *now;
    for (const auto& [key, value] : values)
        next[key] = value;
    const std::int64_t w = server::valueIn(next, kCameraWidth);
    const std::int64_t h = server::valueIn(next, kCameraHeight);
    if (w == server::valueIn(*now, kCameraWidth) && h == server::valueIn(*now, kCameraHeight)) return out;
    auto active = store.activeCalibration(camera);
    if (!active || !*active) return out;
    auto cal = calib::parseCalibration((*active)->calibration.dump());
    if (!cal || cal->image_size.area() <= 0) return out;
    const cv::Size made = cal->image_size;
    if (auto module = moduleWarning(store, next, *cal, w, h)) out.push_back(*module);
    if (made.width == w && made.height == h) return out;
    out.push_back("an image of " + sizeText(w, h) + " gives no pose at all: the active calibration '" +
                  (*active)->name + "' was made for " + sizeText(made.width, made.height) + "; calibrate at " +
                  sizeText(w, h) + " (or go back to " + sizeText(made.width, made.height) + ")");
    return out;
}

// The values stored for `keys` before a change, for a Revert.
SettingMap storedValues(const server::Store& store, const SettingMap& keys, int camera) {
    SettingMap out;
    auto now = store.settings(camera);
    if (!now) return out;
    for (const auto& [key, value] : keys)
        if (auto it = now->find(key); it != now->end()) out.emplace(key, it->second);
    return out;
}

} // namespace

void SettingsApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/settings", Access::Viewer, ctx_.handler(*this, &SettingsApi::getSettings));
    r.add(V::put, "/api/settings", Access::Admin, ctx_.handler(*this, &SettingsApi::putSettings));
    r.add(V::delete_, "/api/settings/{key}", Access::Admin, ctx_.handler(*this, &SettingsApi::resetSetting));
    r.add(V::get, "/api/restart", Access::Viewer, ctx_.handler(*this, &SettingsApi::getRestart));
    r.add(V::post, "/api/restart", Access::Admin, ctx_.handler(*this, &SettingsApi::postRestart));
    r.add(V::get, "/api/read-rate", Access::Viewer, ctx_.handler(*this, &SettingsApi::getReadRate));
}

// ?camera=K (1..N; camera 1 without it): camera K's values; for a camera other than 1 only its
// own keys (docs/store.md "Several cameras"), the reader's being camera 1's listing.
Response SettingsApi::getSettings(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    auto out = listed(*camera);
    if (!out) return ctx_.fromError(out.error());
    return jsonResponse({{"camera", *camera}, {"settings", *out}});
}

// Each setting with, where the service runs another value, `effective` and `effective_why` (and
// `pending` when a restart applies the stored one).
Expected<json> SettingsApi::listed(int camera) const {
    auto list = ctx_.backend().store->listSettings(camera);
    if (!list) return list.error();
    const auto& running = ctx_.backend().service_settings.running;
    const auto now = running ? running(camera) : std::nullopt;
    std::map<std::string, EffectiveValue, std::less<>> effective;
    if (now) effective = effectiveValues(*list, *now);
    json out = json::array();
    for (const auto& s : *list) {
        json j = settingJson(s);
        if (const auto e = effective.find(s.spec->key); e != effective.end() && !s.spec->secret) {
            j["effective"] = e->second.value;
            j["effective_why"] = e->second.why;
            j["pending"] = e->second.pending;
        }
        out.push_back(std::move(j));
    }
    return out;
}

// The stored "restart" settings the running service does not use yet, of every camera.
Response SettingsApi::getRestart(RequestContext& /*ctx*/) {
    const ServiceSettingsHooks& hooks = ctx_.backend().service_settings;
    json pending = json::array();
    for (int k = 1; k <= static_cast<int>(ctx_.cameras().size()); ++k) {
        auto list = listed(k);
        if (!list) return ctx_.fromError(list.error());
        for (const auto& s : *list) {
            if (!s.value("pending", false)) continue;
            pending.push_back({{"key", s["key"]},
                               {"label", s["label"]},
                               {"camera", k},
                               {"stored", s["value"]},
                               {"effective", s["effective"]}});
        }
    }
    return jsonResponse({{"pending", pending}, {"can_restart", static_cast<bool>(hooks.restart)}});
}

// The service stops as on SIGTERM (frames finished, clients told) and starts again; the answer
// goes out first. The session survives: it is in the store.
Response SettingsApi::postRestart(RequestContext& ctx) {
    const auto& restart = ctx_.backend().service_settings.restart;
    if (!restart)
        return errorResponse(http::status::service_unavailable,
                             "this reader cannot restart itself: restart the service (systemctl restart fima-reader)");
    ctx_.audit(server::EventLevel::Warning, "'" + ctx.principal->user + "' restarts the reader from the web UI");
    restart();
    return jsonResponse({{"ok", true}, {"restarting", true}});
}

// The warnings standing after a camera change that made the read rate fall (web/read_rate.hpp).
Response SettingsApi::getReadRate(RequestContext& /*ctx*/) {
    const auto& warnings = ctx_.backend().service_settings.read_rate_warnings;
    return jsonResponse({{"warnings", warnings ? warnings() : json::array()}});
}

// ?camera=K: stored as camera K's (a reader's key for a camera other than 1 is refused, nothing
// stored), and those that apply live applied to camera K (the reader's keys to every camera).
Response SettingsApi::putSettings(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    if (!body->is_object() || body->empty())
        return errorResponse(http::status::bad_request, "the body must be a JSON object of key: value, at least one");
    SettingMap values;
    for (const auto& [key, value] : body->items())
        values.emplace(key, value);
    // A new camera format first: a camera refusing it leaves the store as it was.
    const std::vector<std::string> warnings = changeWarnings(ctx_.store(), values, *camera);
    const SettingMap watched = cameraKeys(values);
    const SettingMap previous = storedValues(ctx_.store(), watched, *camera);
    std::string note;
    if (auto refused = formats_.applyFormatFirst(values, *camera, ctx.principal->user, note)) return *refused;
    if (auto s = ctx_.backend().store->setSettings(values, *camera); !s) return ctx_.fromError(s.error());
    std::string keys;
    for (const auto& [key, value] : values)
        keys += (keys.empty() ? "" : ", ") + key;
    ctx_.audit(server::EventLevel::Info,
               "'" + ctx.principal->user + "' changed settings" + ctx_.cameraSuffix(*camera) + ": " + keys);
    ctx_.notifySettings(values, *camera);
    if (const auto& watch = ctx_.backend().service_settings.watch_read_rate;
        watch && !watched.empty() && previous != watched)
        watch(*camera, previous, watched);
    json applied = json::object();
    for (const auto& [key, value] : values)
        applied[key] = server::settingApplyName(server::findSetting(key)->apply); // stored: a known key
    json out{{"ok", true}, {"camera", *camera}, {"applies", applied}};
    if (!note.empty()) out["note"] = note;
    if (!warnings.empty()) out["warnings"] = warnings;
    for (const auto& w : warnings)
        ctx_.audit(server::EventLevel::Warning, "settings" + ctx_.cameraSuffix(*camera) + ": " + w);
    return jsonResponse(out);
}

Response SettingsApi::resetSetting(RequestContext& ctx) {
    const std::string& key = ctx.param("key");
    const server::SettingSpec* spec = server::findSetting(key);
    if (spec == nullptr) return errorResponse(http::status::not_found, "no setting '" + key + "'");
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    std::string note;
    if (auto refused = formats_.applyFormatFirst({{key, spec->default_value}}, *camera, ctx.principal->user, note))
        return *refused;
    if (auto s = ctx_.backend().store->resetSetting(key, *camera); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info,
               "'" + ctx.principal->user + "' reset setting " + key + ctx_.cameraSuffix(*camera) + " to its default");
    auto value = ctx_.backend().store->setting(key, *camera);
    if (value) ctx_.notifySettings({{key, *value}}, *camera);
    json out{{"ok", true}};
    if (!note.empty()) out["note"] = note;
    return jsonResponse(out);
}

} // namespace fima::web
