#include "server/light/light_driver.hpp"

#include <array>
#include <string>

namespace fima::server {
namespace {

constexpr std::array kDrivers{std::pair{LightDriver::Auto, "auto"}, std::pair{LightDriver::None, "none"},
                              std::pair{LightDriver::Simulated, "simulated"}, std::pair{LightDriver::Gpio, "gpio"},
                              std::pair{LightDriver::Pwm, "pwm"}};

} // namespace

std::string_view lightDriverName(LightDriver driver) {
    for (const auto& [d, name] : kDrivers)
        if (d == driver) return name;
    return "?";
}

// Each value is checked by the settings schema, whose error names the key and its rule.
Expected<LightDriverOptions> lightDriverFrom(const SettingMap& values) {
    LightDriverOptions o;
    auto driver = findValue(values, setting::kLightDriver);
    if (!driver) return driver.error();
    if (*driver) {
        for (const auto& [d, name] : kDrivers)
            if (**driver == name) o.driver = d;
    }
    auto chip = findValue(values, setting::kLightGpioChip);
    auto line = findValue(values, setting::kLightGpioLine);
    auto active_low = findValue(values, setting::kLightGpioActiveLow);
    auto pwm_chip = findValue(values, setting::kLightPwmChip);
    auto pwm_channel = findValue(values, setting::kLightPwmChannel);
    for (const auto* e :
         {chip ? nullptr : &chip.error(), line ? nullptr : &line.error(), active_low ? nullptr : &active_low.error(),
          pwm_chip ? nullptr : &pwm_chip.error(), pwm_channel ? nullptr : &pwm_channel.error()})
        if (e != nullptr) return *e;
    if (*chip) o.gpio.chip = **chip;
    if (*line) o.gpio.offset = static_cast<unsigned>(**line);
    if (*active_low) o.gpio.active_low = **active_low;
    if (*pwm_chip) o.pwm.chip = static_cast<unsigned>(**pwm_chip);
    if (*pwm_channel) o.pwm.channel = static_cast<unsigned>(**pwm_channel);
    return o;
}

Expected<std::unique_ptr<FillLight>> openHardwareLight(const LightDriverOptions& options,
                                                       const GpioLineOpener& open_line) {
    if (options.driver == LightDriver::Gpio) {
        auto line = open_line(options.gpio);
        if (!line) {
            return Error{line.error().code, "light.driver gpio: " + options.gpio.chip + " line " +
                                                std::to_string(options.gpio.offset) + ": " + line.error().message};
        }
        return std::unique_ptr<FillLight>(std::make_unique<GpioLight>(std::move(*line)));
    }
    if (options.driver == LightDriver::Pwm) {
        auto light = PwmLight::open(options.pwm);
        if (!light) {
            return Error{light.error().code, "light.driver pwm: pwmchip" + std::to_string(options.pwm.chip) +
                                                 " channel " + std::to_string(options.pwm.channel) + ": " +
                                                 light.error().message};
        }
        return std::unique_ptr<FillLight>(std::move(*light));
    }
    return invalidArgument("light.driver " + std::string(lightDriverName(options.driver)) + " is not a hardware light");
}

} // namespace fima::server
