#include "web/api/camera.hpp"

#include "server/camera/frame_source.hpp"
#include "server/store/settings.hpp"

namespace fima::web {
namespace {

using server::SettingMap;
namespace setting = server::setting;

} // namespace

Expected<std::optional<CameraFormats::CameraFormat>> CameraFormats::formatChange(const SettingMap& changed,
                                                                                 int camera) const {
    if (!ctx_.backend().change_camera_format ||
        !(server::holds(changed, setting::kCameraWidth) || server::holds(changed, setting::kCameraHeight) ||
          server::holds(changed, setting::kCameraFps))) {
        return std::optional<CameraFormat>();
    }
    // A store that cannot keep the change must not change the camera either.
    if (ctx_.backend().store->readOnly()) return ctx_.backend().store->setSettings(changed, camera).error();
    auto stored = ctx_.backend().store->settings(camera);
    if (!stored) return stored.error();
    SettingMap effective = *stored;
    for (const auto& [key, value] : changed) {
        auto valid = server::validateSetting(key, value);
        if (!valid) return valid.error();
        // As the store refuses it (Store::setSettings), before the camera is asked.
        if (camera > 1 && !server::findSetting(key)->per_camera)
            return invalidArgument(key + " is the reader's, the same for every camera: set it for camera 1");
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

std::optional<Response> CameraFormats::applyFormatFirst(const SettingMap& changed, int camera, const std::string& user,
                                                        std::string& note) const {
    auto format = formatChange(changed, camera);
    if (!format) return ctx_.fromError(format.error());
    if (!*format) return std::nullopt;
    const CameraFormat& f = **format;
    auto taken = ctx_.backend().change_camera_format(camera, f.width, f.height, f.fps);
    if (!taken) {
        ctx_.audit(server::EventLevel::Warning,
                   "'" + user + "' asked for camera format " + server::describeFormat(f.width, f.height, f.fps) +
                       ctx_.cameraSuffix(camera, "for") + ", refused: " + taken.error().message);
        return errorResponse(http::status::unprocessable_entity, taken.error().message);
    }
    note = *taken;
    return std::nullopt;
}

} // namespace fima::web
