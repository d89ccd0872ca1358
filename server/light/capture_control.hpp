// What the capture thread does to the camera and the fill light besides grabbing frames: the
// stored settings that apply live (camera.width, camera.height, camera.fps, camera.exposure_us,
// camera.gain_db, camera.exposure_mode, light.mode, light.brightness_percent, light.strobe_us;
// docs/store.md), the Modbus light switch,
// and the automatic exposure loop (exposure_controller.hpp), which in manual mode leaves the
// exposure and the light's brightness as they were set.
// Thread-safety: thread-bound to the capture thread (it owns the camera and the light).
#pragma once

#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include "core/common/expected.hpp"
#include "server/camera/frame_source.hpp"
#include "server/light/exposure_controller.hpp"
#include "server/light/fill_light.hpp"
#include "server/store/settings.hpp"

namespace fima::server {

enum class LightMode { Off, On, Strobe };
[[nodiscard]] std::optional<LightMode> parseLightMode(std::string_view name); // "off", "on", "strobe"

// The settings' own defaults are the schema's: defaultCaptureSettings() (a value-initialised one is
// all zeros, not a usable setting).
struct CaptureSettings {
    double exposure_us = 0;
    double gain_db = 0;
    bool auto_exposure = false; // camera.exposure_mode "auto": the loop moves exposure and brightness
    LightMode light_mode = LightMode::Off;
    double brightness = 0; // 0..1
    std::chrono::microseconds strobe_width{0};
    // The format asked of the camera (camera.width, camera.height, camera.fps).
    int width = 0;
    int height = 0;
    double fps = 0;
};

// The settings of `values` (a store's settings, as Store::settings() gives them; missing keys
// keep `base`'s). Errors: a value of the wrong type or out of range (the store validates them
// first; this is for callers that did not).
[[nodiscard]] Expected<CaptureSettings> captureSettingsFrom(const SettingMap& values, CaptureSettings base = {});
// The settings schema's defaults (camera.exposure_us 2000, light.mode strobe, ...).
[[nodiscard]] CaptureSettings defaultCaptureSettings();

class CaptureControl {
  public:
    // Both borrowed, must outlive it; `light` may be null (no fill light). `loop` must be valid.
    CaptureControl(FrameSource& camera, FillLight* light, ExposureControlOptions loop);

    // Sets the camera (exposure, gain) and the light (mode, brightness, strobe) to `settings`.
    // Every part is tried; the messages say which were refused and why (empty: all taken). The
    // format is taken as the one the camera was opened with (it is not applied again).
    [[nodiscard]] std::vector<std::string> start(const CaptureSettings& settings);
    // The settings among `changed` that apply live, applied; messages as start()'s. A camera
    // refusing the gain (a V4L2 device without a gain control) still takes the exposure. A format
    // already applied (applyFormat) is not applied again.
    [[nodiscard]] std::vector<std::string> apply(const SettingMap& changed);
    // A new format: the camera restarts streaming with it (V4l2Camera::apply, SimulatedCamera::apply).
    // Errors: the camera refuses it; it keeps the previous format, and so does settings().
    [[nodiscard]] Status applyFormat(int width, int height, double fps);
    // The Modbus light switch: off wins over light.mode.
    void setLightOn(bool on);
    // One step of the exposure loop on the measure of a frame taken with the settings in use. In
    // manual mode (or while the light is switched off) it changes nothing and returns nothing.
    std::optional<ExposureDecision> onMeasured(const ExposureMeasurement& measured);

    [[nodiscard]] const CaptureSettings& settings() const { return settings_; }
    // What the loop works from: the exposure and brightness last applied.
    [[nodiscard]] const ExposureSettings& exposure() const { return exposure_; }

  private:
    [[nodiscard]] LightState lightState() const;
    void applyLight(std::vector<std::string>& problems);
    void applyCamera(const CameraSettings& cs, std::vector<std::string>& problems);

    FrameSource& camera_;
    FillLight* light_;
    ExposureControlOptions loop_;
    CaptureSettings settings_;
    ExposureSettings exposure_;
    bool light_on_ = true;
};

} // namespace fima::server
