// The settings: listed with the schema's labels and rules and the value the service uses where it
// is not the stored one, stored all or nothing (with warnings for a change that costs poses),
// reset (docs/http-api.md "Settings", docs/store.md §3); a change of the camera's format goes to
// the camera first (web/api/camera.hpp). The restart the stored "restart" settings wait for
// (/api/restart) and the read-rate warnings after a camera change (/api/read-rate).
// Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "web/api/api_context.hpp"
#include "web/api/camera.hpp"

namespace fima::web {

class SettingsApi {
  public:
    explicit SettingsApi(ApiContext& ctx) : ctx_(ctx), formats_(ctx) {}
    void addRoutes(Router& router);

  private:
    Response getSettings(RequestContext& ctx);
    Response putSettings(RequestContext& ctx);
    Response resetSetting(RequestContext& ctx);
    Response getRestart(RequestContext& ctx);
    Response postRestart(RequestContext& ctx);
    Response getReadRate(RequestContext& ctx);
    // Camera `camera`'s settings as listed, each with the value in effect where it differs.
    [[nodiscard]] Expected<nlohmann::json> listed(int camera) const;

    ApiContext& ctx_;
    CameraFormats formats_;
};

} // namespace fima::web
