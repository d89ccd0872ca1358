// What the REST API's resources share (web/api/*.hpp, docs/http-api.md): the backend they read
// and change (WebBackend), the audit trail, errors as answers (400 with the message, or 500 with
// fixed words and the detail to the log), the notifications to the service, and the guard every
// handler runs in. Helpers for request fields are in namespace api.
// Thread-safety: thread-safe (const after construction; the backend's parts are thread-safe).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "web/authenticator.hpp"
#include "web/live_view.hpp"
#include "web/reader_metrics.hpp"
#include "web/router.hpp"
#include "web/running_settings.hpp"

namespace fima::web {

struct WebBackend {
    server::Store* store = nullptr;   // required
    server::ResultBus* bus = nullptr; // may be null: no latest result, no capture
    std::string stream;               // camera 1's pipeline stream (its name)
    // Every camera's name, camera 1 first (docs/server.md "Several cameras"): camera k's results
    // are those of stream cameras[k - 1]. Empty: one camera, `stream`.
    std::vector<std::string> cameras;
    LiveView* live = nullptr; // may be null; told of web.stream_* changes
    std::string version;      // shown in /api/status
    // The running service's status as JSON (fps, latency, camera state, listeners); may be empty.
    // Called from worker threads: thread-safe and quick.
    std::function<nlohmann::json()> status;
    // Called after settings were stored for camera `camera` (1..N), with the changed keys and
    // their new values, so that those that apply live do (exposure, gain, light): that camera
    // takes them all, the others the reader's keys among them (docs/server.md "Several cameras").
    // Thread-safe and quick; may be empty.
    std::function<void(int camera, const server::SettingMap& changed)> apply_settings;
    // Called before settings that change camera `camera`'s format (camera.width, camera.height,
    // camera.fps) are stored, with the format they make: that running camera restarts streaming
    // with it, or refuses it (PUT /api/settings answers 422 with the message and nothing is
    // stored). Returns a note for the answer ("a replay keeps its recorded size"), or empty.
    // Thread-safe; blocks until the camera answers (seconds at most). Empty: the format is only
    // stored, and applies at the next start.
    std::function<Expected<std::string>(int camera, int width, int height, double fps)> change_camera_format;
    // Called after camera `camera`'s active calibration may have changed (activated, accepted
    // from the wizard, uploaded active, deleted), or every camera's (`camera` 0: a restore), so
    // that its pose takes it up. Thread-safe and quick.
    std::function<void(int camera)> calibration_changed;
    // The service's log (a log line and a stored event); thread-safe. Empty: events go to the
    // store alone.
    std::function<void(server::EventLevel, const std::string& source, const std::string& message)> log_event;
    // Called once the first admin is set up (the service removes the setup code's file). May be empty.
    std::function<void()> setup_done;
    // The settings as the service runs them, its restart and its read-rate watch (web/running_settings.hpp).
    ServiceSettingsHooks service_settings;
    // The reader's metrics for GET /metrics (web/reader_metrics.hpp); thread-safe and quick (a
    // scrape a second). Empty: /metrics is 404.
    std::function<Expected<ReaderMetrics>()> metrics;
};

// The live view's options from the store's web.stream_fps, web.stream_width and web.jpeg_quality
// (the rest, and any the store cannot read, from `base`).
[[nodiscard]] LiveViewOptions liveViewOptions(const server::Store& store, LiveViewOptions base = {});

class ApiContext {
  public:
    ApiContext(WebBackend backend, Authenticator& auth);

    [[nodiscard]] const WebBackend& backend() const { return backend_; }
    [[nodiscard]] server::Store& store() const { return *backend_.store; }
    [[nodiscard]] Authenticator& auth() const { return auth_; }
    // Every camera's name, camera 1 first (at least one: `stream` when the backend lists none).
    [[nodiscard]] const std::vector<std::string>& cameras() const { return cameras_; }
    // The camera a request names with its `camera` query parameter (1..N; camera 1 without it;
    // parseCameraNumber's rule). Errors (invalid argument: fromError answers 400): anything else.
    [[nodiscard]] Expected<int> requestCamera(const RequestContext& ctx) const;
    // How the audit trail names camera `camera`: "" for camera 1 (its lines read as with one
    // camera), else " of camera 2 (rear)" (`with` instead of "of": " for camera 2 (rear)").
    [[nodiscard]] std::string cameraSuffix(int camera, const char* with = "of") const;

    // The audit trail: a line in the log and an event (source "web") for each security-relevant
    // action and each write: accounts set up, logins and refused logins, logouts, user changes,
    // settings changed or reset, calibrations added, activated or deleted, markers added, changed,
    // deleted or imported, restores. Names, roles, client addresses, setting keys, calibration ids
    // and names, payloads; never a password or token.
    void audit(server::EventLevel level, const std::string& message) const;
    // An Error as the answer: 400 with its message, or (Io, Internal) 500 with a fixed text, the
    // message to the log and the event log (it names the store's file, may quote SQL).
    [[nodiscard]] Response fromError(const Error& e) const;
    // Settings were stored for `camera`: the live view and the service take those that apply live.
    void notifySettings(const server::SettingMap& changed, int camera = 1) const;
    // `camera`'s active calibration may have changed (0: every camera's): its pose takes it up.
    void notifyCalibration(int camera) const;

    // `resource`'s handler `f` as the router takes it, run in the guard: an exception other than a
    // JSON type error in the body (which the router answers 400) is audited with the route and
    // answered 500 without its text.
    template <typename Resource>
    [[nodiscard]] Handler handler(Resource& resource, Response (Resource::*f)(RequestContext&)) const {
        return [this, &resource, f](RequestContext& ctx) { return guarded([&] { return (resource.*f)(ctx); }, ctx); };
    }

  private:
    [[nodiscard]] Response guarded(const std::function<Response()>& call, const RequestContext& ctx) const;

    WebBackend backend_;
    Authenticator& auth_;
    std::vector<std::string> cameras_;
};

namespace api {

inline constexpr std::size_t kUploadLimit = std::size_t{16} * 1024 * 1024; // images, calibration files
inline constexpr std::size_t kRestoreLimit = std::size_t{8} * 1024 * 1024; // a configuration backup
inline constexpr std::size_t kCsvLimit = std::size_t{2} * 1024 * 1024;     // a marker registry CSV

// {"ok": true}, or `body`.
[[nodiscard]] Response ok(const nlohmann::json& body = {{"ok", true}});
// A whole decimal integer, or none.
[[nodiscard]] std::optional<std::int64_t> parseInt(std::string_view text);
// A whole finite decimal number, or none.
[[nodiscard]] std::optional<double> parseDouble(const std::string& text);
// A required string field of a JSON object body (errors name the field).
[[nodiscard]] Expected<std::string> stringField(const nlohmann::json& body, const char* name);
// A file name from a payload: safe characters only, at most 64.
[[nodiscard]] std::string fileStem(std::string_view payload);

} // namespace api
} // namespace fima::web
