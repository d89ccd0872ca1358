// The settings: listed with the schema's labels and rules, stored all or nothing, reset (docs/http-api.md "Settings",
// docs/store.md §3); a change of the camera's format goes to the camera first (web/api/camera.hpp). Thread-safety:
// thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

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

    ApiContext& ctx_;
    CameraFormats formats_;
};

} // namespace fima::web
