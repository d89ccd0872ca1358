// The REST API of docs/http-api.md: one handler per endpoint, each a function from a
// RequestContext to a Response, registered on a Router with its access level and body limit.
// Every input is checked (bad input: 400 with {"error": why}; nothing stored changes).
//
// What the API reads and changes comes in through WebBackend: the store (settings,
// calibrations, markers, events, counters, users), the result bus (the latest result, frames
// for the calibration wizard), and the service's hooks (its live status; applying stored
// settings that take effect without a restart).
// Thread-safety: thread-safe; handlers run on the HTTP server's worker threads. The calibration
// wizard (web/api/calibration_wizard.hpp) is thread-safe of its own.
#pragma once

#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/calib/board.hpp"
#include "core/calib/calibration.hpp"
#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "web/api/calibration_wizard.hpp"
#include "web/authenticator.hpp"
#include "web/event_throttle.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"

namespace fima::web {

struct WebBackend {
    server::Store* store = nullptr;   // required
    server::ResultBus* bus = nullptr; // may be null: no latest result, no capture
    std::string stream;               // the pipeline stream shown (the camera's id)
    LiveView* live = nullptr;         // may be null; told of web.stream_* changes
    std::string version;              // shown in /api/status
    // The running service's status as JSON (fps, latency, camera state, listeners); may be empty.
    // Called from worker threads: thread-safe and quick.
    std::function<nlohmann::json()> status;
    // Called after settings were stored, with the changed keys and their new values, so that those
    // that apply live do (exposure, gain, light). Thread-safe and quick; may be empty.
    std::function<void(const server::SettingMap& changed)> apply_settings;
    // Called before settings that change the camera's format (camera.width, camera.height,
    // camera.fps) are stored, with the format they make: the running camera restarts streaming
    // with it, or refuses it (PUT /api/settings answers 422 with the message and nothing is
    // stored). Returns a note for the answer ("a replay keeps its recorded size"), or empty.
    // Thread-safe; blocks until the camera answers (seconds at most). Empty: the format is only
    // stored, and applies at the next start.
    std::function<Expected<std::string>(int width, int height, double fps)> change_camera_format;
    // Called after the active calibration may have changed (activated, accepted from the wizard,
    // uploaded active, deleted, restored), so that the pose takes it up. Thread-safe and quick.
    std::function<void()> calibration_changed;
    // The service's log (a log line and a stored event); thread-safe. Empty: events go to the
    // store alone.
    std::function<void(server::EventLevel, const std::string& source, const std::string& message)> log_event;
    // Called once the first admin is set up (the service removes the setup code's file). May be empty.
    std::function<void()> setup_done;
};

// The live view's options from the store's web.stream_fps, web.stream_width and web.jpeg_quality
// (the rest from `base`).
[[nodiscard]] LiveViewOptions liveViewOptions(const server::Store& store, LiveViewOptions base = {});

class WebApi {
  public:
    WebApi(WebBackend backend, Authenticator& auth);

    // Every endpoint of docs/http-api.md, and the static assets for other paths.
    void addRoutes(Router& router);

  private:
    // The audit trail: a line in the log and an event (source "web") for each security-relevant
    // action and each write: accounts set up, logins and refused logins, logouts, user changes,
    // settings changed or reset, calibrations added, activated or deleted, markers added, changed,
    // deleted or imported, restores. Names, roles, client addresses, setting keys, calibration ids
    // and names, payloads; never a password or token.
    void audit(server::EventLevel level, const std::string& message) const;
    // A refused login or setup: audited, but at most once a minute per client address (the
    // count of the others in the next line).
    void auditRefusal(const std::string& message, const std::string& client, http::status status) const;
    [[nodiscard]] static Response refusalResponse(const LoginRefusal& refusal);

    Response authState(RequestContext& ctx);
    Response authSetup(RequestContext& ctx);
    Response authLogin(RequestContext& ctx);
    Response authLogout(RequestContext& ctx);
    Response listUsers(RequestContext& ctx);
    Response addUser(RequestContext& ctx);
    Response deleteUser(RequestContext& ctx);
    Response setPassword(RequestContext& ctx);

    Response status(RequestContext& ctx);
    Response latestResult(RequestContext& ctx);
    Response liveSocket(RequestContext& ctx);

    Response getSettings(RequestContext& ctx);
    Response putSettings(RequestContext& ctx);
    Response resetSetting(RequestContext& ctx);

    Response listCalibrations(RequestContext& ctx);
    Response uploadCalibration(RequestContext& ctx);
    Response downloadCalibration(RequestContext& ctx);
    Response activateCalibration(RequestContext& ctx);
    Response deleteCalibration(RequestContext& ctx);

    Response listMarkers(RequestContext& ctx);
    Response addMarker(RequestContext& ctx);
    Response updateMarker(RequestContext& ctx);
    Response deleteMarker(RequestContext& ctx);
    Response importMarkers(RequestContext& ctx);
    Response renderMarker(RequestContext& ctx);
    Response renderBoard(RequestContext& ctx);

    Response listEvents(RequestContext& ctx);
    Response exportEvents(RequestContext& ctx);

    Response backup(RequestContext& ctx);
    Response restore(RequestContext& ctx);

    Response wizardState(RequestContext& ctx);
    Response wizardStart(RequestContext& ctx);
    Response wizardCapture(RequestContext& ctx);
    Response wizardUpload(RequestContext& ctx);
    Response wizardDeleteView(RequestContext& ctx);
    Response wizardCompute(RequestContext& ctx);
    Response wizardAccept(RequestContext& ctx);
    Response wizardResult(RequestContext& ctx);

    // Adds a view to the wizard: 201 with the state and "added", or 400 why not.
    [[nodiscard]] Response addWizardView(cv::Mat gray, std::string source);
    // Grants a login: the cookies and the body.
    [[nodiscard]] Response granted(const LoginGrant& grant, http::status status) const;
    void notifySettings(const server::SettingMap& changed) const;
    // An Error as the answer: 400 with its message, or (Io, Internal) 500 with a fixed text, the
    // message to the log and the event log (it names the store's file, may quote SQL).
    [[nodiscard]] Response fromError(const Error& e) const;
    // Runs a handler; an exception other than a JSON type error is logged and answered 500.
    [[nodiscard]] Response guarded(Response (WebApi::*handler)(RequestContext&), RequestContext& ctx);
    struct CameraFormat {
        int width = 0;
        int height = 0;
        double fps = 0;
    };
    // The camera's format that `changed` makes over the stored settings, if it differs from the
    // stored one (and the service takes formats live). Errors: a value the store would refuse.
    [[nodiscard]] Expected<std::optional<CameraFormat>> formatChange(const server::SettingMap& changed) const;
    // That format, handed to the camera before anything is stored: the error response (400 for a
    // bad value, 422 for a format the camera refuses), or nothing (`note`: the service's note).
    [[nodiscard]] std::optional<Response> applyFormatFirst(const server::SettingMap& changed, const std::string& user,
                                                           std::string& note) const;
    void notifyCalibration() const;

    WebBackend backend_;
    Authenticator& auth_;

    mutable EventThrottle refusals_; // of refused logins, by client address
    CalibrationWizard wizard_;
};

} // namespace fima::web
