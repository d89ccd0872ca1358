#include "web/api/api_context.hpp"

#include <charconv>
#include <chrono>
#include <cmath>

#include "core/common/log_text.hpp"
#include "server/store/settings.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using server::SettingMap;
namespace setting = server::setting;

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

} // namespace

// A store that cannot be read keeps `base`'s value (the live view goes on as it was).
LiveViewOptions liveViewOptions(const server::Store& store, LiveViewOptions base) {
    if (auto v = store.setting(setting::kWebStreamFps)) base.stream_fps = static_cast<double>(*v);
    if (auto v = store.setting(setting::kWebStreamWidth)) base.stream_width = static_cast<int>(*v);
    if (auto v = store.setting(setting::kWebJpegQuality)) base.jpeg_quality = static_cast<int>(*v);
    return base;
}

ApiContext::ApiContext(WebBackend backend, Authenticator& auth)
    : backend_(std::move(backend)), auth_(auth),
      cameras_(backend_.cameras.empty() ? std::vector<std::string>{backend_.stream} : backend_.cameras) {}

// 400 for what the caller can fix, with its message (the store's rules: a key and its rule, a
// line of a CSV; no path, no SQL). 500 for the store or a library failing: the detail to the log.
Response ApiContext::fromError(const Error& e) const {
    if (e.code != Error::Code::Io && e.code != Error::Code::Internal)
        return errorResponse(http::status::bad_request, e.message);
    audit(server::EventLevel::Error, "a request failed: " + e.message);
    return errorResponse(http::status::internal_server_error, publicFailure(e));
}

Response ApiContext::guarded(const std::function<Response()>& call, const RequestContext& ctx) const {
    try {
        return call();
    } catch (const nlohmann::json::exception&) { throw; } catch (const std::exception& e) {
        audit(server::EventLevel::Error, std::string("internal error in ") +
                                             std::string(http::to_string(ctx.request.method())) + " " + ctx.path +
                                             ": " + e.what());
        return errorResponse(http::status::internal_server_error, "internal error; see the event log");
    }
}

void ApiContext::audit(server::EventLevel level, const std::string& message) const {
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

Expected<int> ApiContext::requestCamera(const RequestContext& ctx) const {
    return parseCameraNumber(ctx.queryValue("camera"), cameras_.size());
}

std::string ApiContext::cameraSuffix(int camera, const char* with) const {
    if (camera == 1 || camera < 1 || static_cast<std::size_t>(camera) > cameras_.size()) return "";
    return std::string(" ") + with + " camera " + std::to_string(camera) + " (" +
           cameras_[static_cast<std::size_t>(camera - 1)] + ")";
}

void ApiContext::notifySettings(const SettingMap& changed, int camera) const {
    if (backend_.live) backend_.live->setOptions(liveViewOptions(*backend_.store, backend_.live->options()));
    // Only what applies live goes to the service: a restart setting handed on was logged as
    // "applied live" while it waited for the restart (the banner said so).
    SettingMap live;
    for (const auto& [key, value] : changed) {
        const server::SettingSpec* spec = server::findSetting(key);
        if (spec != nullptr && spec->apply == server::SettingApply::Live) live.emplace(key, value);
    }
    if (backend_.apply_settings && !live.empty()) backend_.apply_settings(camera, live);
}

void ApiContext::notifyCalibration(int camera) const {
    if (backend_.calibration_changed) backend_.calibration_changed(camera);
}

namespace api {

Response ok(const json& body) { return jsonResponse(body); }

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

// A file name from a payload: safe characters only.
std::string fileStem(std::string_view payload) {
    std::string out;
    for (const char c : payload)
        out += std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' ? c : '_';
    return out.empty() ? "marker" : out.substr(0, 64);
}

} // namespace api
} // namespace fima::web
