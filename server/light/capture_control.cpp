#include "server/light/capture_control.hpp"

#include <cassert>

namespace fima::server {

std::optional<LightMode> parseLightMode(std::string_view name) {
    if (name == "off") return LightMode::Off;
    if (name == "on") return LightMode::On;
    if (name == "strobe") return LightMode::Strobe;
    return std::nullopt;
}

// Each value is checked by the settings schema (server/store/settings.cpp), whose error names the
// key and its rule.
Expected<CaptureSettings> captureSettingsFrom(const SettingMap& values, CaptureSettings base) {
    namespace key = setting;
    CaptureSettings s = base;
    std::optional<Error> error;
    // Sets `field` from `values`' value of `k` (converted by `as`), or keeps the first error.
    const auto take = [&](auto k, auto& field, auto as) {
        auto v = findValue(values, k);
        if (!v)
            error = error ? error : std::optional{v.error()};
        else if (*v)
            field = as(**v);
    };
    const auto same = [](auto v) { return v; };
    take(key::kCameraExposureUs, s.exposure_us, [](std::int64_t v) { return static_cast<double>(v); });
    take(key::kCameraGainDb, s.gain_db, same);
    take(key::kCameraExposureMode, s.auto_exposure, [](const std::string& v) { return v == "auto"; });
    take(key::kLightMode, s.light_mode,
         [](const std::string& v) { return parseLightMode(v).value_or(LightMode::Off); });
    take(key::kLightBrightnessPercent, s.brightness, [](std::int64_t v) { return static_cast<double>(v) / 100.0; });
    take(key::kLightStrobeUs, s.strobe_width, [](std::int64_t v) { return std::chrono::microseconds(v); });
    take(key::kCameraWidth, s.width, [](std::int64_t v) { return static_cast<int>(v); });
    take(key::kCameraHeight, s.height, [](std::int64_t v) { return static_cast<int>(v); });
    take(key::kCameraFps, s.fps, [](std::int64_t v) { return static_cast<double>(v); });
    if (error) return *error;
    return s;
}

CaptureSettings defaultCaptureSettings() {
    auto s = captureSettingsFrom(defaultSettings());
    assert(s.ok()); // the defaults pass their own rules (the settings tests check every one)
    return *s;
}

CaptureControl::CaptureControl(FrameSource& camera, FillLight* light, ExposureControlOptions loop)
    : camera_(camera), light_(light), loop_(loop) {}

LightState CaptureControl::lightState() const {
    LightState ls;
    ls.enabled = light_on_ && settings_.light_mode != LightMode::Off;
    ls.brightness = exposure_.brightness;
    ls.strobe = settings_.light_mode == LightMode::Strobe;
    ls.strobe_width = settings_.strobe_width;
    return ls;
}

void CaptureControl::applyLight(std::vector<std::string>& problems) {
    if (light_ == nullptr) return;
    if (auto s = light_->apply(lightState()); !s)
        problems.push_back("light " + light_->id() + ": " + s.error().message);
}

void CaptureControl::applyCamera(const CameraSettings& cs, std::vector<std::string>& problems) {
    if (auto s = camera_.apply(cs); !s) problems.push_back("camera " + camera_.id() + ": " + s.error().message);
}

std::vector<std::string> CaptureControl::start(const CaptureSettings& settings) {
    settings_ = settings;
    exposure_ = {settings.exposure_us, settings.brightness};
    std::vector<std::string> problems;
    CameraSettings exposure;
    exposure.exposure_us = settings.exposure_us;
    applyCamera(exposure, problems);
    CameraSettings gain;
    gain.gain_db = settings.gain_db;
    applyCamera(gain, problems);
    applyLight(problems);
    return problems;
}

Status CaptureControl::applyFormat(int width, int height, double fps) {
    CameraSettings cs;
    cs.width = width;
    cs.height = height;
    cs.fps = fps;
    if (auto s = camera_.apply(cs); !s) {
        // V4L2's messages name the device already.
        const bool named = s.error().message.rfind(camera_.id(), 0) == 0;
        return named ? s.error() : Error{s.error().code, "camera " + camera_.id() + ": " + s.error().message};
    }
    settings_.width = width;
    settings_.height = height;
    settings_.fps = fps;
    return Done{};
}

std::vector<std::string> CaptureControl::apply(const SettingMap& changed) {
    std::vector<std::string> problems;
    auto next = captureSettingsFrom(changed, settings_);
    if (!next) {
        problems.push_back(next.error().message);
        return problems;
    }
    const CaptureSettings before = settings_;
    settings_ = *next;
    settings_.width = before.width; // applyFormat's to change
    settings_.height = before.height;
    settings_.fps = before.fps;
    if (next->width != before.width || next->height != before.height || next->fps != before.fps) {
        if (auto s = applyFormat(next->width, next->height, next->fps); !s) problems.push_back(s.error().message);
    }
    // Manual mode keeps the exposure and brightness stored; switching to it goes back to them.
    const bool to_manual = before.auto_exposure && !settings_.auto_exposure;
    if (holds(changed, setting::kCameraExposureUs) || to_manual) {
        CameraSettings cs;
        cs.exposure_us = settings_.exposure_us;
        const std::size_t n = problems.size();
        applyCamera(cs, problems);
        if (problems.size() == n) exposure_.exposure_us = settings_.exposure_us;
    }
    if (holds(changed, setting::kCameraGainDb)) {
        CameraSettings cs;
        cs.gain_db = settings_.gain_db;
        applyCamera(cs, problems);
    }
    if (holds(changed, setting::kLightBrightnessPercent) || to_manual) exposure_.brightness = settings_.brightness;
    if (holds(changed, setting::kLightMode) || holds(changed, setting::kLightStrobeUs) ||
        holds(changed, setting::kLightBrightnessPercent) || to_manual) {
        applyLight(problems);
    }
    return problems;
}

void CaptureControl::setLightOn(bool on) {
    if (on == light_on_) return;
    light_on_ = on;
    std::vector<std::string> ignored; // the switch is retried with the next change
    applyLight(ignored);
}

std::optional<ExposureDecision> CaptureControl::onMeasured(const ExposureMeasurement& measured) {
    if (!settings_.auto_exposure || light_ == nullptr) return std::nullopt;
    ExposureDecision d = nextExposure(loop_, exposure_, measured);
    if (!d.changed) return d;
    CameraSettings cs;
    cs.exposure_us = d.settings.exposure_us;
    LightState ls = lightState();
    ls.brightness = d.settings.brightness;
    if (camera_.apply(cs) && light_->apply(ls)) exposure_ = d.settings;
    return d;
}

} // namespace fima::server
