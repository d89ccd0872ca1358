#include "server/light/capture_control.hpp"

#include <cmath>
#include <tuple>

namespace fima::server {
namespace {

Expected<double> numberIn(const nlohmann::json& v, std::string_view key, double lo, double hi) {
    if (!v.is_number() || !std::isfinite(v.get<double>()) || v.get<double>() < lo || v.get<double>() > hi) {
        return invalidArgument(std::string(key) + " must be a number in " + std::to_string(lo) + ".." +
                               std::to_string(hi));
    }
    return v.get<double>();
}

} // namespace

std::optional<LightMode> parseLightMode(std::string_view name) {
    if (name == "off") return LightMode::Off;
    if (name == "on") return LightMode::On;
    if (name == "strobe") return LightMode::Strobe;
    return std::nullopt;
}

Expected<CaptureSettings> captureSettingsFrom(const SettingMap& values, CaptureSettings base) {
    CaptureSettings s = base;
    if (auto it = values.find("camera.exposure_us"); it != values.end()) {
        auto v = numberIn(it->second, it->first, 10, 100000);
        if (!v) return v.error();
        s.exposure_us = *v;
    }
    if (auto it = values.find("camera.gain_db"); it != values.end()) {
        auto v = numberIn(it->second, it->first, 0, 48);
        if (!v) return v.error();
        s.gain_db = *v;
    }
    if (auto it = values.find("camera.exposure_mode"); it != values.end()) {
        const auto& v = it->second;
        if (!v.is_string() || (v.get<std::string>() != "auto" && v.get<std::string>() != "manual"))
            return invalidArgument("camera.exposure_mode must be \"auto\" or \"manual\"");
        s.auto_exposure = v.get<std::string>() == "auto";
    }
    if (auto it = values.find("light.mode"); it != values.end()) {
        const auto mode = it->second.is_string() ? parseLightMode(it->second.get<std::string>()) : std::nullopt;
        if (!mode) return invalidArgument("light.mode must be \"off\", \"on\" or \"strobe\"");
        s.light_mode = *mode;
    }
    if (auto it = values.find("light.brightness_percent"); it != values.end()) {
        auto v = numberIn(it->second, it->first, 0, 100);
        if (!v) return v.error();
        s.brightness = *v / 100.0;
    }
    if (auto it = values.find("light.strobe_us"); it != values.end()) {
        auto v = numberIn(it->second, it->first, 10, 100000);
        if (!v) return v.error();
        s.strobe_width = std::chrono::microseconds(std::llround(*v));
    }
    // The store's ranges (server/store/settings.cpp).
    for (auto [key, field, lo, hi] :
         {std::tuple{"camera.width", &s.width, 160, 4096}, std::tuple{"camera.height", &s.height, 120, 3072}}) {
        if (auto it = values.find(key); it != values.end()) {
            if (!it->second.is_number_integer() || it->second.get<std::int64_t>() < lo ||
                it->second.get<std::int64_t>() > hi) {
                return invalidArgument(std::string(key) + " must be an integer in " + std::to_string(lo) + ".." +
                                       std::to_string(hi));
            }
            *field = it->second.get<int>();
        }
    }
    if (auto it = values.find("camera.fps"); it != values.end()) {
        auto v = numberIn(it->second, it->first, 1, 240);
        if (!v) return v.error();
        s.fps = *v;
    }
    return s;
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
    if (changed.contains("camera.exposure_us") || to_manual) {
        CameraSettings cs;
        cs.exposure_us = settings_.exposure_us;
        const std::size_t n = problems.size();
        applyCamera(cs, problems);
        if (problems.size() == n) exposure_.exposure_us = settings_.exposure_us;
    }
    if (changed.contains("camera.gain_db")) {
        CameraSettings cs;
        cs.gain_db = settings_.gain_db;
        applyCamera(cs, problems);
    }
    if (changed.contains("light.brightness_percent") || to_manual) exposure_.brightness = settings_.brightness;
    if (changed.contains("light.mode") || changed.contains("light.strobe_us") ||
        changed.contains("light.brightness_percent") || to_manual) {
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
