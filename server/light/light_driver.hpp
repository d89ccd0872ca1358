// Which fill light the service drives: the setting light.driver and the device settings beside it
// (light.gpio_chip, light.gpio_line, light.gpio_active_low, light.pwm_chip, light.pwm_channel;
// docs/store.md), read once at start, and the GPIO or PWM light they name, opened.
// Thread-safety: functions of their arguments; the light returned is the caller's (FillLight's).
#pragma once

#include <functional>
#include <memory>
#include <string_view>

#include "core/common/expected.hpp"
#include "server/light/fill_light.hpp"
#include "server/light/gpio_light.hpp"
#include "server/light/pwm_light.hpp"
#include "server/store/settings.hpp"

namespace fima::server {

enum class LightDriver {
    Auto,      // the simulated light with the simulated camera, none with any other
    None,      // no fill light
    Simulated, // the simulated light (only the simulated camera sees it)
    Gpio,      // GpioLight on one line: on/off and exposure strobe
    Pwm,       // PwmLight on a sysfs channel: brightness
};
[[nodiscard]] std::string_view lightDriverName(LightDriver driver);

struct LightDriverOptions {
    LightDriver driver = LightDriver::Auto;
    GpioLineOptions gpio;
    PwmOptions pwm;
};

// The options of `values` (Store::settings(); missing keys keep the defaults). Errors: a value of
// the wrong type or out of range, named by key (the store validates them first; this is for
// callers that did not).
[[nodiscard]] Expected<LightDriverOptions> lightDriverFrom(const SettingMap& values);

using GpioLineOpener = std::function<Expected<std::unique_ptr<GpioLine>>(const GpioLineOptions&)>;

// Opens the GPIO or PWM light of `options` (`open_line`: the seam tests replace libgpiod with).
// Errors: another driver (Auto, None and Simulated are the caller's to make), or the device
// refusing, with the driver, the device and the reason ("light.driver gpio: gpiochip7 line 3: ...").
[[nodiscard]] Expected<std::unique_ptr<FillLight>> openHardwareLight(const LightDriverOptions& options,
                                                                     const GpioLineOpener& open_line = openGpioLine);

} // namespace fima::server
