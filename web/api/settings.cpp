#include "web/api/settings.hpp"

#include "server/store/settings.hpp"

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
           {"applies", server::settingApplyName(spec.apply)}};
    if (spec.type == server::SettingType::Int || spec.type == server::SettingType::Double) {
        j["min"] = spec.min;
        j["max"] = spec.max;
    }
    if (spec.type == server::SettingType::Enum) j["allowed"] = spec.allowed;
    if (!s.problem.empty()) j["problem"] = s.problem;
    return j;
}

} // namespace

void SettingsApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/settings", Access::Viewer, ctx_.handler(*this, &SettingsApi::getSettings));
    r.add(V::put, "/api/settings", Access::Admin, ctx_.handler(*this, &SettingsApi::putSettings));
    r.add(V::delete_, "/api/settings/{key}", Access::Admin, ctx_.handler(*this, &SettingsApi::resetSetting));
}

Response SettingsApi::getSettings(RequestContext& /*ctx*/) {
    auto list = ctx_.backend().store->listSettings();
    if (!list) return ctx_.fromError(list.error());
    json out = json::array();
    for (const auto& s : *list)
        out.push_back(settingJson(s));
    return jsonResponse({{"settings", out}});
}

Response SettingsApi::putSettings(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    if (!body->is_object() || body->empty())
        return errorResponse(http::status::bad_request, "the body must be a JSON object of key: value, at least one");
    SettingMap values;
    for (const auto& [key, value] : body->items())
        values.emplace(key, value);
    // A new camera format first: a camera refusing it leaves the store as it was.
    std::string note;
    if (auto refused = formats_.applyFormatFirst(values, ctx.principal->user, note)) return *refused;
    if (auto s = ctx_.backend().store->setSettings(values); !s) return ctx_.fromError(s.error());
    std::string keys;
    for (const auto& [key, value] : values)
        keys += (keys.empty() ? "" : ", ") + key;
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' changed settings: " + keys);
    ctx_.notifySettings(values);
    json applied = json::object();
    for (const auto& [key, value] : values)
        applied[key] = server::settingApplyName(server::findSetting(key)->apply); // stored: a known key
    json out{{"ok", true}, {"applies", applied}};
    if (!note.empty()) out["note"] = note;
    return jsonResponse(out);
}

Response SettingsApi::resetSetting(RequestContext& ctx) {
    const std::string& key = ctx.param("key");
    const server::SettingSpec* spec = server::findSetting(key);
    if (spec == nullptr) return errorResponse(http::status::not_found, "no setting '" + key + "'");
    std::string note;
    if (auto refused = formats_.applyFormatFirst({{key, spec->default_value}}, ctx.principal->user, note))
        return *refused;
    if (auto s = ctx_.backend().store->resetSetting(key); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' reset setting " + key + " to its default");
    auto value = ctx_.backend().store->setting(key);
    if (value) ctx_.notifySettings({{key, *value}});
    json out{{"ok", true}};
    if (!note.empty()) out["note"] = note;
    return jsonResponse(out);
}

} // namespace fima::web
