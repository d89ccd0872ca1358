#include "web/web_api.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/common/image_decode.hpp"
#include "core/common/log_text.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/marker/marker_render.hpp"
#include "server/camera/frame_source.hpp"
#include "server/pipeline/frame_result_json.hpp"
#include "server/store/calibration_json.hpp"
#include "server/store/settings.hpp"
#include "web/static_assets.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using server::SettingMap;
namespace setting = server::setting;

constexpr std::size_t kUploadLimit = std::size_t{16} * 1024 * 1024; // images, calibration files
constexpr std::size_t kRestoreLimit = std::size_t{8} * 1024 * 1024; // a configuration backup
constexpr std::size_t kCsvLimit = std::size_t{2} * 1024 * 1024;     // a marker registry CSV
constexpr int kMaxWebRasterSide = 8192;                             // a marker PNG: 64 MB of gray pixels at most

// What a 500 answer says: what failed and what to check, in fixed words. Never the error's own
// message, which names the store's file and may quote SQL or a library's text (that goes to the
// log and the event log). The store's remedies (server/store/sqlite.cpp) are recognised by their
// words and said again in these.
std::string publicFailure(const Error& e) {
    if (e.code != Error::Code::Io) return "internal error; see the event log";
    const std::string& m = e.message;
    const auto has = [&](const char* words) { return m.find(words) != std::string::npos; };
    std::string why = "the store failed";
    if (has("removed or replaced under the running reader")) {
        why += ": its file was removed or replaced under the running reader (restart the reader)";
    } else if (has("is full")) {
        why += ": the disk holding it is full (free space)";
    } else if (has("read-only") || has("cannot be written")) {
        why += ": it cannot be written (read-only)";
    } else if (has("the system refused to read or write")) {
        why += ": the system refused to read or write its files (check the disk)";
    } else if (has("damaged") || has("not a FiMa store")) {
        why += ": its file is damaged (restore a backup)";
    } else if (has("holds the store's lock")) {
        why += ": another process holds its lock";
    }
    return why + "; nothing of this change was saved; see the event log";
}

Response ok(const json& body = {{"ok", true}}) { return jsonResponse(body); }

std::optional<std::int64_t> parseInt(std::string_view text) {
    std::int64_t v = 0;
    const auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
    if (ec != std::errc{} || ptr != text.data() + text.size()) return std::nullopt;
    return v;
}

std::optional<double> parseDouble(const std::string& text) {
    if (text.empty()) return std::nullopt;
    std::size_t used = 0;
    try {
        const double v = std::stod(text, &used);
        if (used != text.size() || !std::isfinite(v)) return std::nullopt;
        return v;
    } catch (const std::exception&) { return std::nullopt; }
}

// A required string field of a JSON object body.
Expected<std::string> stringField(const json& body, const char* name) {
    if (!body.is_object()) return invalidArgument("the body must be a JSON object");
    const auto it = body.find(name);
    if (it == body.end() || !it->is_string())
        return invalidArgument(std::string("'") + name + "': a string is required");
    return it->get<std::string>();
}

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

// The store's summary (the one `fima config calibration list` shows), with the record's fields.
json calibrationSummary(const server::CalibrationRecord& r) {
    json j{{"id", r.id}, {"name", r.name}, {"active", r.active}, {"created_ms", r.created_ms}};
    const server::CalibrationSummary s = server::summarizeCalibration(r.calibration);
    j["summary"] = server::describe(s);
    if (!s.usable) {
        j["problem"] = s.problem;
        return j;
    }
    j["image_size"] = {{"width", s.width}, {"height", s.height}};
    j["rms_px"] = s.rms_px;
    j["fx"] = s.fx;
    j["fy"] = s.fy;
    return j;
}

Expected<server::EventFilter> eventFilter(const RequestContext& ctx, int default_limit) {
    server::EventFilter f;
    f.limit = default_limit;
    if (const auto* level = ctx.queryValue("level"); level && !level->empty()) {
        const auto l = server::parseEventLevel(*level);
        if (!l) return invalidArgument("level: one of debug, info, warning, error");
        f.min_level = *l;
    }
    if (const auto* source = ctx.queryValue("source")) f.source = *source;
    for (const auto& [name, field] : {std::pair{"from_ms", &f.from_ms}, std::pair{"to_ms", &f.to_ms}}) {
        if (const auto* v = ctx.queryValue(name); v && !v->empty()) {
            const auto n = parseInt(*v);
            if (!n) return invalidArgument(std::string(name) + ": an integer (ms since 1970)");
            *field = *n;
        }
    }
    if (const auto* v = ctx.queryValue("limit"); v && !v->empty()) {
        const auto n = parseInt(*v);
        if (!n || *n < 1 || *n > 100000) return invalidArgument("limit: an integer from 1 to 100000");
        f.limit = static_cast<int>(*n);
    }
    return f;
}

bool containsFolded(std::string_view text, std::string_view needle) {
    if (needle.empty()) return true;
    const auto lower = [](unsigned char c) { return static_cast<char>(std::tolower(c)); };
    return std::search(text.begin(), text.end(), needle.begin(), needle.end(),
                       [&](char a, char b) { return lower(a) == lower(b); }) != text.end();
}

json eventJson(const server::LogEvent& e) {
    json j{{"id", e.id},
           {"time_ms", e.time_ms},
           {"time_utc", server::utcTime(e.time_ms)},
           {"level", server::eventLevelName(e.level)},
           {"source", e.source},
           {"message", e.message}};
    if (e.data) j["data"] = *e.data;
    return j;
}

std::string bytesToString(const std::vector<std::uint8_t>& bytes) { return {bytes.begin(), bytes.end()}; }

// A file name from a payload: safe characters only.
std::string fileStem(std::string_view payload) {
    std::string out;
    for (const char c : payload)
        out += std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' ? c : '_';
    return out.empty() ? "marker" : out.substr(0, 64);
}

} // namespace

LiveViewOptions liveViewOptions(const server::Store& store, LiveViewOptions base) {
    base.stream_fps = static_cast<double>(store.get(setting::kWebStreamFps));
    base.stream_width = static_cast<int>(store.get(setting::kWebStreamWidth));
    base.jpeg_quality = static_cast<int>(store.get(setting::kWebJpegQuality));
    return base;
}

WebApi::WebApi(WebBackend backend, Authenticator& auth) : backend_(std::move(backend)), auth_(auth) {}

// 400 for what the caller can fix, with its message (the store's rules: a key and its rule, a
// line of a CSV; no path, no SQL). 500 for the store or a library failing: the detail to the log.
Response WebApi::fromError(const Error& e) const {
    if (e.code != Error::Code::Io && e.code != Error::Code::Internal)
        return errorResponse(http::status::bad_request, e.message);
    audit(server::EventLevel::Error, "a request failed: " + e.message);
    return errorResponse(http::status::internal_server_error, publicFailure(e));
}

// An exception out of a handler: a JSON type error in the body goes on to the router (400); any
// other is logged here with the route and answered 500 without its text.
Response WebApi::guarded(Response (WebApi::*handler)(RequestContext&), RequestContext& ctx) {
    try {
        return (this->*handler)(ctx);
    } catch (const nlohmann::json::exception&) { throw; } catch (const std::exception& e) {
        audit(server::EventLevel::Error, std::string("internal error in ") +
                                             std::string(http::to_string(ctx.request.method())) + " " + ctx.path +
                                             ": " + e.what());
        return errorResponse(http::status::internal_server_error, "internal error; see the event log");
    }
}

void WebApi::addRoutes(Router& r) {
    using V = http::verb;
    auto h = [this](Response (WebApi::*f)(RequestContext&)) {
        return [this, f](RequestContext& ctx) { return guarded(f, ctx); };
    };
    r.add(V::get, "/api/auth/state", Access::Public, h(&WebApi::authState));
    r.add(V::post, "/api/auth/setup", Access::Public, h(&WebApi::authSetup));
    r.add(V::post, "/api/auth/login", Access::Public, h(&WebApi::authLogin));
    r.add(V::post, "/api/auth/logout", Access::Viewer, h(&WebApi::authLogout));
    r.add(V::get, "/api/users", Access::Admin, h(&WebApi::listUsers));
    r.add(V::post, "/api/users", Access::Admin, h(&WebApi::addUser));
    r.add(V::delete_, "/api/users/{name}", Access::Admin, h(&WebApi::deleteUser));
    r.add(V::put, "/api/users/{name}/password", Access::Admin, h(&WebApi::setPassword));

    r.add(V::get, "/api/status", Access::Viewer, h(&WebApi::status));
    r.add(V::get, "/api/result/latest", Access::Viewer, h(&WebApi::latestResult));
    r.add(V::get, "/api/live", Access::Viewer, h(&WebApi::liveSocket));

    r.add(V::get, "/api/settings", Access::Viewer, h(&WebApi::getSettings));
    r.add(V::put, "/api/settings", Access::Admin, h(&WebApi::putSettings));
    r.add(V::delete_, "/api/settings/{key}", Access::Admin, h(&WebApi::resetSetting));

    r.add(V::get, "/api/calibrations", Access::Viewer, h(&WebApi::listCalibrations));
    r.add(V::post, "/api/calibrations", Access::Admin, h(&WebApi::uploadCalibration), kUploadLimit);
    r.add(V::get, "/api/calibrations/{id}", Access::Viewer, h(&WebApi::downloadCalibration));
    r.add(V::post, "/api/calibrations/{id}/activate", Access::Admin, h(&WebApi::activateCalibration));
    r.add(V::delete_, "/api/calibrations/{id}", Access::Admin, h(&WebApi::deleteCalibration));

    r.add(V::get, "/api/markers", Access::Viewer, h(&WebApi::listMarkers));
    r.add(V::post, "/api/markers", Access::Admin, h(&WebApi::addMarker));
    r.add(V::post, "/api/markers/import", Access::Admin, h(&WebApi::importMarkers), kCsvLimit);
    r.add(V::put, "/api/markers/{payload}", Access::Admin, h(&WebApi::updateMarker));
    r.add(V::delete_, "/api/markers/{payload}", Access::Admin, h(&WebApi::deleteMarker));
    r.add(V::get, "/api/generate/marker", Access::Viewer, h(&WebApi::renderMarker));
    r.add(V::get, "/api/generate/board", Access::Viewer, h(&WebApi::renderBoard));

    r.add(V::get, "/api/events", Access::Viewer, h(&WebApi::listEvents));
    r.add(V::get, "/api/events/export", Access::Viewer, h(&WebApi::exportEvents));

    r.add(V::get, "/api/config/backup", Access::Admin, h(&WebApi::backup));
    r.add(V::post, "/api/config/restore", Access::Admin, h(&WebApi::restore), kRestoreLimit);

    r.add(V::get, "/api/calibration/wizard", Access::Viewer, h(&WebApi::wizardState));
    r.add(V::post, "/api/calibration/wizard/start", Access::Admin, h(&WebApi::wizardStart));
    r.add(V::post, "/api/calibration/wizard/capture", Access::Admin, h(&WebApi::wizardCapture));
    r.add(V::post, "/api/calibration/wizard/upload", Access::Admin, h(&WebApi::wizardUpload), kUploadLimit);
    r.add(V::delete_, "/api/calibration/wizard/views/{id}", Access::Admin, h(&WebApi::wizardDeleteView));
    r.add(V::post, "/api/calibration/wizard/compute", Access::Admin, h(&WebApi::wizardCompute));
    r.add(V::post, "/api/calibration/wizard/accept", Access::Admin, h(&WebApi::wizardAccept));
    r.add(V::get, "/api/calibration/wizard/result", Access::Viewer, h(&WebApi::wizardResult));

    r.setStaticHandler([](RequestContext& ctx) { return staticAssetResponse(ctx.path); });
}

// ---- access ----

Response WebApi::granted(const LoginGrant& grant, http::status status) const {
    Response res = jsonResponse({{"user", grant.principal.user},
                                 {"role", server::userRoleName(grant.principal.role)},
                                 {"csrf_token", grant.principal.csrf_token}},
                                status);
    const auto lifetime = auth_.options().session_lifetime;
    res.insert(http::field::set_cookie, Authenticator::sessionCookie(grant, lifetime));
    res.insert(http::field::set_cookie, Authenticator::csrfCookie(grant, lifetime));
    return res;
}

void WebApi::audit(server::EventLevel level, const std::string& message) const {
    if (backend_.log_event) return backend_.log_event(level, "web", logText(message, 1024));
    if (backend_.store == nullptr || backend_.store->readOnly()) return;
    server::LogEvent e;
    e.time_ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
            .count();
    e.level = level;
    e.source = "web";
    e.message = logText(message, 1024);
    static_cast<void>(backend_.store->appendEvent(e)); // an audit line lost is no reason to refuse the request
}

Response WebApi::authState(RequestContext& ctx) {
    auto setup = auth_.setupRequired();
    if (!setup) return fromError(setup.error());
    const auto who = auth_.authenticate(ctx.request);
    json j{{"setup_required", *setup}, {"logged_in", who.has_value()}};
    if (who) {
        j["user"] = who->user;
        j["role"] = server::userRoleName(who->role);
        j["csrf_token"] = who->csrf_token;
    }
    return jsonResponse(j);
}

Response WebApi::authSetup(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto user = stringField(*body, "user");
    if (!user) return fromError(user.error());
    auto password = stringField(*body, "password");
    if (!password) return fromError(password.error());
    const auto code_field = body->find("code");
    const std::string code = code_field != body->end() && code_field->is_string() ? code_field->get<std::string>() : "";
    auto outcome = auth_.setup(*user, *password, code, ctx.client, Authenticator::Clock::now());
    if (auto* refusal = std::get_if<LoginRefusal>(&outcome)) {
        if (refusal->status == http::status::forbidden || refusal->status == http::status::too_many_requests)
            auditRefusal("first-run setup refused from " + ctx.client, ctx.client, refusal->status);
        return refusalResponse(*refusal);
    }
    audit(server::EventLevel::Info, "first admin '" + logText(*user, 64) + "' set up from " + ctx.client);
    if (backend_.setup_done) backend_.setup_done();
    return granted(std::get<LoginGrant>(outcome), http::status::created);
}

Response WebApi::authLogin(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto user = stringField(*body, "user");
    if (!user) return fromError(user.error());
    auto password = stringField(*body, "password");
    if (!password) return fromError(password.error());
    auto outcome = auth_.login(*user, *password, ctx.client, Authenticator::Clock::now());
    if (auto* refusal = std::get_if<LoginRefusal>(&outcome)) {
        auditRefusal("login refused for '" + logText(*user, 64) + "' from " + ctx.client, ctx.client, refusal->status);
        return refusalResponse(*refusal);
    }
    audit(server::EventLevel::Info, "'" + logText(*user, 64) + "' logged in from " + ctx.client);
    return granted(std::get<LoginGrant>(outcome), http::status::ok);
}

Response WebApi::refusalResponse(const LoginRefusal& refusal) {
    Response res = errorResponse(refusal.status, refusal.message);
    if (refusal.retry_after_s > 0) res.set(http::field::retry_after, std::to_string(refusal.retry_after_s));
    return res;
}

void WebApi::auditRefusal(const std::string& message, const std::string& client, http::status status) const {
    // A guesser's thousands a minute make one event per address a minute, with the count of the rest.
    const auto held = refusals_.admit(client, EventThrottle::Clock::now());
    if (!held) return;
    std::string line = message + " (" + std::to_string(static_cast<unsigned>(status)) + ")";
    if (*held > 0)
        line += "; " + std::to_string(*held) + " more refused from " + client + " before it, not logged each";
    audit(server::EventLevel::Warning, line);
}

Response WebApi::authLogout(RequestContext& ctx) {
    auth_.logout(*ctx.principal);
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' logged out");
    Response res = ok();
    res.insert(http::field::set_cookie, Authenticator::clearedCookie(kSessionCookie, true));
    res.insert(http::field::set_cookie, Authenticator::clearedCookie(kCsrfCookie, false));
    return res;
}

Response WebApi::listUsers(RequestContext& /*ctx*/) {
    auto users = backend_.store->users();
    if (!users) return fromError(users.error());
    json list = json::array();
    for (const auto& u : *users)
        list.push_back({{"user", u.name}, {"role", server::userRoleName(u.role)}, {"created_ms", u.created_ms}});
    return jsonResponse({{"users", list}});
}

Response WebApi::addUser(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto user = stringField(*body, "user");
    if (!user) return fromError(user.error());
    auto password = stringField(*body, "password");
    if (!password) return fromError(password.error());
    auto role_name = stringField(*body, "role");
    if (!role_name) return fromError(role_name.error());
    const auto role = server::parseUserRole(*role_name);
    if (!role) return errorResponse(http::status::bad_request, "role: admin or viewer");
    if (auto s = auth_.addUser(*user, *password, *role); !s) return fromError(s.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added " + *role_name + " '" + *user + "'");
    return jsonResponse({{"user", *user}, {"role", *role_name}}, http::status::created);
}

Response WebApi::deleteUser(RequestContext& ctx) {
    if (auto s = backend_.store->deleteUser(ctx.param("name")); !s) return fromError(s.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' deleted user '" + ctx.param("name") + "'");
    return ok();
}

Response WebApi::setPassword(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto password = stringField(*body, "password");
    if (!password) return fromError(password.error());
    if (auto s = auth_.changePassword(ctx.param("name"), *password); !s) return fromError(s.error());
    audit(server::EventLevel::Info,
          "'" + ctx.principal->user + "' changed the password of '" + ctx.param("name") + "'");
    return ok();
}

// ---- status and results ----

Response WebApi::status(RequestContext& /*ctx*/) {
    json j{{"version", backend_.version}};
    j["service"] = backend_.status ? backend_.status() : json::object();
    auto counters = backend_.store->counters();
    if (!counters) return fromError(counters.error());
    j["counters"] = *counters;
    if (backend_.live) {
        const auto ls = backend_.live->stats();
        j["live_view"] = {{"messages", ls.messages}, {"bus_dropped", ls.bus_dropped}, {"viewers", ls.viewers}};
    }
    return jsonResponse(j);
}

Response WebApi::latestResult(RequestContext& /*ctx*/) {
    const server::ResultPtr r = backend_.bus ? backend_.bus->latest(backend_.stream) : nullptr;
    return jsonResponse({{"result", r ? server::frameResultJson(*r) : json(nullptr)}});
}

Response WebApi::liveSocket(RequestContext& /*ctx*/) {
    Response res = errorResponse(http::status::upgrade_required, "the live view is a WebSocket: connect with Upgrade");
    res.set(http::field::upgrade, "websocket");
    return res;
}

// ---- settings ----

Response WebApi::getSettings(RequestContext& /*ctx*/) {
    auto list = backend_.store->listSettings();
    if (!list) return fromError(list.error());
    json out = json::array();
    for (const auto& s : *list)
        out.push_back(settingJson(s));
    return jsonResponse({{"settings", out}});
}

void WebApi::notifySettings(const SettingMap& changed) const {
    if (backend_.live) backend_.live->setOptions(liveViewOptions(*backend_.store, backend_.live->options()));
    if (backend_.apply_settings) backend_.apply_settings(changed);
}

Expected<std::optional<WebApi::CameraFormat>> WebApi::formatChange(const SettingMap& changed) const {
    if (!backend_.change_camera_format ||
        !(server::holds(changed, setting::kCameraWidth) || server::holds(changed, setting::kCameraHeight) ||
          server::holds(changed, setting::kCameraFps))) {
        return std::optional<CameraFormat>();
    }
    // A store that cannot keep the change must not change the camera either.
    if (backend_.store->readOnly()) return backend_.store->setSettings(changed).error();
    auto stored = backend_.store->settings();
    if (!stored) return stored.error();
    SettingMap effective = *stored;
    for (const auto& [key, value] : changed) {
        auto valid = server::validateSetting(key, value);
        if (!valid) return valid.error();
        effective[key] = *valid;
    }
    if (auto s = server::validateSettings(effective); !s) return s.error();
    const auto format = [](const SettingMap& m) {
        return CameraFormat{static_cast<int>(server::valueIn(m, setting::kCameraWidth)),
                            static_cast<int>(server::valueIn(m, setting::kCameraHeight)),
                            static_cast<double>(server::valueIn(m, setting::kCameraFps))};
    };
    const CameraFormat next = format(effective);
    const CameraFormat now = format(*stored);
    if (next.width == now.width && next.height == now.height && next.fps == now.fps)
        return std::optional<CameraFormat>();
    return std::optional<CameraFormat>(next);
}

std::optional<Response> WebApi::applyFormatFirst(const SettingMap& changed, const std::string& user,
                                                 std::string& note) const {
    auto format = formatChange(changed);
    if (!format) return fromError(format.error());
    if (!*format) return std::nullopt;
    const CameraFormat& f = **format;
    auto taken = backend_.change_camera_format(f.width, f.height, f.fps);
    if (!taken) {
        audit(server::EventLevel::Warning, "'" + user + "' asked for camera format " +
                                               server::describeFormat(f.width, f.height, f.fps) +
                                               ", refused: " + taken.error().message);
        return errorResponse(http::status::unprocessable_entity, taken.error().message);
    }
    note = *taken;
    return std::nullopt;
}

Response WebApi::putSettings(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    if (!body->is_object() || body->empty())
        return errorResponse(http::status::bad_request, "the body must be a JSON object of key: value, at least one");
    SettingMap values;
    for (const auto& [key, value] : body->items())
        values.emplace(key, value);
    // A new camera format first: a camera refusing it leaves the store as it was.
    std::string note;
    if (auto refused = applyFormatFirst(values, ctx.principal->user, note)) return *refused;
    if (auto s = backend_.store->setSettings(values); !s) return fromError(s.error());
    std::string keys;
    for (const auto& [key, value] : values)
        keys += (keys.empty() ? "" : ", ") + key;
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' changed settings: " + keys);
    notifySettings(values);
    json applied = json::object();
    for (const auto& [key, value] : values)
        applied[key] = server::settingApplyName(server::findSetting(key)->apply); // stored: a known key
    json out{{"ok", true}, {"applies", applied}};
    if (!note.empty()) out["note"] = note;
    return jsonResponse(out);
}

Response WebApi::resetSetting(RequestContext& ctx) {
    const std::string& key = ctx.param("key");
    const server::SettingSpec* spec = server::findSetting(key);
    if (spec == nullptr) return errorResponse(http::status::not_found, "no setting '" + key + "'");
    std::string note;
    if (auto refused = applyFormatFirst({{key, spec->default_value}}, ctx.principal->user, note)) return *refused;
    if (auto s = backend_.store->resetSetting(key); !s) return fromError(s.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' reset setting " + key + " to its default");
    auto value = backend_.store->setting(key);
    if (value) notifySettings({{key, *value}});
    json out{{"ok", true}};
    if (!note.empty()) out["note"] = note;
    return jsonResponse(out);
}

void WebApi::notifyCalibration() const {
    if (backend_.calibration_changed) backend_.calibration_changed();
}

// ---- calibrations ----

Response WebApi::listCalibrations(RequestContext& /*ctx*/) {
    auto list = backend_.store->calibrations();
    if (!list) return fromError(list.error());
    json out = json::array();
    for (const auto& c : *list)
        out.push_back(calibrationSummary(c));
    return jsonResponse({{"calibrations", out}});
}

Response WebApi::uploadCalibration(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto name = stringField(*body, "name");
    if (!name) return fromError(name.error());
    if (!body->contains("calibration")) return errorResponse(http::status::bad_request, "'calibration': required");
    const bool activate = body->value("activate", false);
    auto id = backend_.store->addCalibration(*name, (*body)["calibration"], activate);
    if (!id) return fromError(id.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added calibration " + std::to_string(*id) + " '" +
                                        *name + "'" + (activate ? " as the active one" : ""));
    if (activate) notifyCalibration();
    return jsonResponse({{"id", *id}, {"name", *name}, {"active", activate}}, http::status::created);
}

namespace {
// "3 'bench'" for the audit trail ("3" alone when the store cannot say).
std::string calibrationLabel(const server::Store& store, std::int64_t id) {
    auto c = store.calibration(id);
    return std::to_string(id) + (c ? " '" + c->name + "'" : "");
}

std::optional<std::int64_t> idParam(const RequestContext& ctx) {
    const auto id = parseInt(ctx.param("id"));
    if (!id || *id < 1) return std::nullopt;
    return id;
}
} // namespace

Response WebApi::downloadCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    auto c = backend_.store->calibration(*id);
    if (!c) return errorResponse(http::status::not_found, c.error().message);
    return fileResponse(c->calibration.dump(2) + "\n", "application/json", fileStem(c->name) + ".json");
}

Response WebApi::activateCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    if (auto s = backend_.store->activateCalibration(*id); !s) return fromError(s.error());
    audit(server::EventLevel::Info,
          "'" + ctx.principal->user + "' activated calibration " + calibrationLabel(*backend_.store, *id));
    notifyCalibration();
    return jsonResponse({{"ok", true}, {"applies", "live"}});
}

Response WebApi::deleteCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    const std::string label = calibrationLabel(*backend_.store, *id); // before it is gone
    if (auto s = backend_.store->deleteCalibration(*id); !s) return fromError(s.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' deleted calibration " + label);
    notifyCalibration();
    return ok();
}

// ---- markers ----

Response WebApi::listMarkers(RequestContext& /*ctx*/) {
    auto list = backend_.store->markers();
    if (!list) return fromError(list.error());
    const int k = static_cast<int>(backend_.store->get(setting::kDetectorIdCount));
    json out = json::array();
    for (const auto& m : *list) {
        json j{{"payload", m.payload},
               {"name", m.name},
               {"note", m.note},
               {"created_ms", m.created_ms},
               {"updated_ms", m.updated_ms}};
        if (auto ids = marker::markerIds(m.payload, k)) j["ids"] = {ids->top_right, ids->bottom_left};
        out.push_back(std::move(j));
    }
    json collisions = json::array();
    if (auto c = backend_.store->idCollisions(k)) {
        for (const auto& col : *c)
            collisions.push_back({{"ids", {col.ids.top_right, col.ids.bottom_left}}, {"payloads", col.payloads}});
    }
    return jsonResponse({{"markers", out}, {"id_count", k}, {"collisions", collisions}});
}

namespace {
Expected<server::MarkerEntry> markerFrom(const json& body, std::string payload) {
    if (!body.is_object()) return invalidArgument("the body must be a JSON object");
    server::MarkerEntry e;
    e.payload = std::move(payload);
    for (const auto& [field, target] : {std::pair{"name", &e.name}, std::pair{"note", &e.note}}) {
        if (!body.contains(field)) continue;
        if (!body[field].is_string()) return invalidArgument(std::string("'") + field + "': a string");
        *target = body[field].get<std::string>();
    }
    return e;
}
} // namespace

Response WebApi::addMarker(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto payload = stringField(*body, "payload");
    if (!payload) return fromError(payload.error());
    auto entry = markerFrom(*body, *payload);
    if (!entry) return fromError(entry.error());
    if (auto s = backend_.store->addMarker(*entry); !s) {
        if (s.error().message.find("already") != std::string::npos)
            return errorResponse(http::status::conflict, s.error().message);
        return fromError(s.error());
    }
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' registered marker '" + entry->payload + "'");
    return jsonResponse({{"payload", entry->payload}}, http::status::created);
}

Response WebApi::updateMarker(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto existing = backend_.store->marker(ctx.param("payload"));
    if (!existing) return fromError(existing.error());
    if (!*existing) return errorResponse(http::status::not_found, "no marker '" + ctx.param("payload") + "'");
    auto entry = markerFrom(*body, ctx.param("payload"));
    if (!entry) return fromError(entry.error());
    if (!body->contains("name")) entry->name = (*existing)->name;
    if (!body->contains("note")) entry->note = (*existing)->note;
    if (auto s = backend_.store->updateMarker(*entry); !s) return fromError(s.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' changed marker '" + entry->payload + "'");
    return ok();
}

Response WebApi::deleteMarker(RequestContext& ctx) {
    auto existing = backend_.store->marker(ctx.param("payload"));
    if (!existing) return fromError(existing.error());
    if (!*existing) return errorResponse(http::status::not_found, "no marker '" + ctx.param("payload") + "'");
    if (auto s = backend_.store->deleteMarker(ctx.param("payload")); !s) return fromError(s.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' deleted marker '" + ctx.param("payload") + "'");
    return ok();
}

Response WebApi::importMarkers(RequestContext& ctx) {
    const auto* update = ctx.queryValue("update");
    const bool update_existing = update && (*update == "1" || *update == "true");
    auto report = backend_.store->importMarkersCsv(ctx.request.body(), update_existing);
    if (!report) return fromError(report.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' imported markers: " + std::to_string(report->added) +
                                        " added, " + std::to_string(report->updated) + " updated");
    return jsonResponse({{"added", report->added}, {"updated", report->updated}});
}

Response WebApi::renderMarker(RequestContext& ctx) {
    const auto* payload = ctx.queryValue("payload");
    if (!payload || payload->empty()) return errorResponse(http::status::bad_request, "payload: required");
    marker::MarkerRequest req;
    req.payload = *payload;
    if (const auto* size = ctx.queryValue("size_mm")) {
        const auto v = parseDouble(*size);
        if (!v || *v < 5 || *v > 2000) return errorResponse(http::status::bad_request, "size_mm: 5 to 2000");
        req.size_mm = *v;
    }
    req.id_count = static_cast<int>(backend_.store->get(setting::kDetectorIdCount));
    const std::string format = ctx.queryValue("format") ? *ctx.queryValue("format") : "svg";
    double dpi = 300;
    if (const auto* d = ctx.queryValue("dpi")) {
        const auto v = parseDouble(*d);
        if (!v || *v < 72 || *v > 1200) return errorResponse(http::status::bad_request, "dpi: 72 to 1200");
        dpi = *v;
    }
    auto built = marker::buildMarker(req);
    if (!built) return errorResponse(http::status::bad_request, built.error().message);
    const std::string stem = fileStem(*payload);
    if (format == "svg") return fileResponse(marker::renderSvg(*built), "image/svg+xml", stem + ".svg");
    if (format == "pdf") {
        auto pdf = marker::renderPdf(*built);
        if (!pdf) return fromError(pdf.error());
        return fileResponse(bytesToString(*pdf), "application/pdf", stem + ".pdf");
    }
    if (format == "png") {
        // Any viewer may ask: the raster is bounded so that no request takes more than 64 MB.
        auto gray = marker::rasterize(*built, dpi, kMaxWebRasterSide);
        if (!gray) return errorResponse(http::status::bad_request, gray.error().message);
        auto png = marker::encodePng(*gray, dpi);
        if (!png) return fromError(png.error());
        return fileResponse(bytesToString(*png), "image/png", stem + ".png");
    }
    return errorResponse(http::status::bad_request, "format: svg, pdf or png");
}

Response WebApi::renderBoard(RequestContext& ctx) {
    const std::string spec_text = ctx.queryValue("spec") ? *ctx.queryValue("spec") : calib::formatBoardSpec({});
    auto spec = calib::parseBoardSpec(spec_text);
    if (!spec) return errorResponse(http::status::bad_request, spec.error().message);
    const std::string format = ctx.queryValue("format") ? *ctx.queryValue("format") : "pdf";
    if (format == "svg") {
        auto svg = calib::renderBoardSvg(*spec);
        if (!svg) return fromError(svg.error());
        return fileResponse(std::move(*svg), "image/svg+xml", "charuco-board.svg");
    }
    if (format == "pdf") {
        auto pdf = calib::renderBoardPdf(*spec);
        if (!pdf) return fromError(pdf.error());
        return fileResponse(bytesToString(*pdf), "application/pdf", "charuco-board.pdf");
    }
    if (format == "png") {
        auto raster = calib::rasterizeBoard(*spec, 4.0, 10);
        if (!raster) return errorResponse(http::status::bad_request, raster.error().message);
        auto png = marker::encodePng(raster->image, 4.0 * 25.4);
        if (!png) return fromError(png.error());
        return fileResponse(bytesToString(*png), "image/png", "charuco-board.png");
    }
    return errorResponse(http::status::bad_request, "format: svg, pdf or png");
}

// ---- events ----

Response WebApi::listEvents(RequestContext& ctx) {
    auto filter = eventFilter(ctx, 200);
    if (!filter) return fromError(filter.error());
    const std::string q = ctx.queryValue("q") ? *ctx.queryValue("q") : "";
    // A text search looks through the newest 10000 matching the other filters, then keeps `limit`.
    const int limit = filter->limit;
    if (!q.empty()) filter->limit = std::max(limit, 10000);
    auto events = backend_.store->events(*filter);
    if (!events) return fromError(events.error());
    json out = json::array();
    for (const auto& e : *events) {
        if (static_cast<int>(out.size()) >= limit) break;
        if (!containsFolded(e.message, q) && !containsFolded(e.source, q)) continue;
        out.push_back(eventJson(e));
    }
    return jsonResponse({{"events", out}});
}

Response WebApi::exportEvents(RequestContext& ctx) {
    auto filter = eventFilter(ctx, 100000);
    if (!filter) return fromError(filter.error());
    filter->oldest_first = true;
    const std::string format = ctx.queryValue("format") ? *ctx.queryValue("format") : "csv";
    server::EventExportFormat f = server::EventExportFormat::Csv;
    if (format == "jsonl") {
        f = server::EventExportFormat::JsonLines;
    } else if (format != "csv") {
        return errorResponse(http::status::bad_request, "format: csv or jsonl");
    }
    auto text = backend_.store->exportEvents(*filter, f);
    if (!text) return fromError(text.error());
    return fileResponse(std::move(*text), format == "csv" ? "text/csv" : "application/x-ndjson",
                        "fima-events." + format);
}

// ---- backup and restore ----

Response WebApi::backup(RequestContext& /*ctx*/) {
    auto doc = backend_.store->exportConfiguration();
    if (!doc) return fromError(doc.error());
    return fileResponse(doc->dump(2) + "\n", "application/json", "fima-config.json");
}

Response WebApi::restore(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    if (auto s = backend_.store->importConfiguration(*body); !s) return fromError(s.error());
    audit(server::EventLevel::Warning, "'" + ctx.principal->user + "' restored a configuration backup");
    auto settings = backend_.store->settings();
    if (settings) notifySettings(*settings);
    notifyCalibration();
    return jsonResponse({{"ok", true}, {"applies", "restart"}});
}

// ---- calibration wizard (web/api/calibration_wizard.hpp holds its state) ----

Response WebApi::wizardState(RequestContext& /*ctx*/) { return jsonResponse(wizard_.state()); }

Response WebApi::wizardStart(RequestContext& ctx) {
    calib::BoardSpec spec;
    if (!ctx.request.body().empty()) {
        auto body = ctx.json();
        if (!body) return fromError(body.error());
        if (body->contains("board")) {
            auto text = stringField(*body, "board");
            if (!text) return fromError(text.error());
            auto parsed = calib::parseBoardSpec(*text);
            if (!parsed) return errorResponse(http::status::bad_request, parsed.error().message);
            spec = *parsed;
        }
    }
    wizard_.start(spec);
    return jsonResponse(wizard_.state());
}

Response WebApi::addWizardView(cv::Mat gray, std::string source) {
    auto id = wizard_.addView(std::move(gray), std::move(source));
    if (!id) return fromError(id.error());
    json j = wizard_.state();
    j["added"] = *id;
    return jsonResponse(j, http::status::created);
}

Response WebApi::wizardCapture(RequestContext& /*ctx*/) {
    const server::ResultPtr r = backend_.bus ? backend_.bus->latest(backend_.stream) : nullptr;
    if (!r || r->frame.gray.empty())
        return errorResponse(http::status::conflict, "no camera frame yet: is the camera running?");
    return addWizardView(r->frame.gray.clone(), "camera");
}

Response WebApi::wizardUpload(RequestContext& ctx) {
    const auto& body = ctx.request.body();
    if (body.empty()) return errorResponse(http::status::bad_request, "the body must be a PNG or JPEG image");
    // The header's size checked before OpenCV allocates (core/common/image_decode.hpp).
    auto image =
        decodeImage(std::span(reinterpret_cast<const std::uint8_t*>(body.data()), body.size()), cv::IMREAD_GRAYSCALE);
    if (!image)
        return errorResponse(http::status::bad_request,
                             "the body is not an image this reader takes: " + image.error().message);
    const std::string name = ctx.queryValue("name") ? ctx.queryValue("name")->substr(0, 100) : "upload";
    return addWizardView(std::move(*image), name);
}

Response WebApi::wizardDeleteView(RequestContext& ctx) {
    const auto id = parseInt(ctx.param("id"));
    if (!id || *id < 0 || *id > std::numeric_limits<int>::max() || !wizard_.deleteView(static_cast<int>(*id)))
        return errorResponse(http::status::not_found, "no view '" + ctx.param("id") + "'");
    return jsonResponse(wizard_.state());
}

Response WebApi::wizardCompute(RequestContext& /*ctx*/) {
    auto kept = wizard_.compute();
    if (!kept) return errorResponse(http::status::bad_request, kept.error().message);
    if (!*kept) return errorResponse(http::status::conflict, "the views changed during the computation: compute again");
    return jsonResponse(wizard_.state());
}

Response WebApi::wizardAccept(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return fromError(body.error());
    auto name = stringField(*body, "name");
    if (!name) return fromError(name.error());
    const auto file = wizard_.resultFile();
    if (!file) return errorResponse(http::status::conflict, "compute a calibration first");
    const bool activate = body->value("activate", true);
    auto id = backend_.store->addCalibration(*name, *file, activate);
    if (!id) return fromError(id.error());
    audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added the wizard's calibration as " +
                                        std::to_string(*id) + " '" + *name + "'" +
                                        (activate ? ", the active one" : ""));
    if (activate) notifyCalibration();
    return jsonResponse({{"id", *id}, {"name", *name}, {"applies", "live"}}, http::status::created);
}

Response WebApi::wizardResult(RequestContext& /*ctx*/) {
    const auto file = wizard_.resultFile();
    if (!file) return errorResponse(http::status::not_found, "no computed calibration");
    return fileResponse(file->dump(2) + "\n", "application/json", "calibration.json");
}

} // namespace fima::web
