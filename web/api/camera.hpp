// A change of a camera's format (camera.width, camera.height, camera.fps) made through the
// settings: worked out over that camera's stored settings and handed to that running camera
// before anything is stored, so that a format the camera refuses leaves the store as it was
// (docs/http-api.md "The camera's format"; each camera has its own format).
// Thread-safety: thread-safe (const; the service's hook is thread-safe).
#pragma once

#include <optional>
#include <string>

#include "web/api/api_context.hpp"

namespace fima::web {

class CameraFormats {
  public:
    explicit CameraFormats(ApiContext& ctx) : ctx_(ctx) {}

    struct CameraFormat {
        int width = 0;
        int height = 0;
        double fps = 0;
    };
    // Camera `camera`'s format that `changed` makes over its stored settings, if it differs from
    // the stored one (and the service takes formats live). Errors: a value the store would refuse
    // (a reader's key for a camera other than 1 among them).
    [[nodiscard]] Expected<std::optional<CameraFormat>> formatChange(const server::SettingMap& changed,
                                                                     int camera = 1) const;
    // That format, handed to camera `camera` before anything is stored: the error response (400
    // for a bad value, 422 for a format the camera refuses), or nothing (`note`: the service's).
    [[nodiscard]] std::optional<Response> applyFormatFirst(const server::SettingMap& changed, int camera,
                                                           const std::string& user, std::string& note) const;

  private:
    ApiContext& ctx_;
};

} // namespace fima::web
