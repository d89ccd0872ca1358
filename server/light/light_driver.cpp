#include "server/light/light_driver.hpp"

#include <array>
#include <string>

namespace fima::server {
namespace {

constexpr std::array kDrivers{std::pair{LightDriver::Auto, "auto"}, std::pair{LightDriver::None, "none"},
                              std::pair{LightDriver::Simulated, "simulated"}, std::pair{LightDriver::Gpio, "gpio"},
                              std::pair{LightDriver::Pwm, "pwm"}};

Expected<unsigned> unsignedIn(const SettingMap& values, const char* key, unsigned fallback, unsigned max) {
    const auto it = values.find(key);
    if (it == values.end()) return fallback;
    if (!it->second.is_number_integer() || it->second.get<std::int64_t>() < 0 || it->second.get<std::int64_t>() > max) {
        return invalidArgument(std::string(key) + " must be an integer in 0.." + std::to_string(max));
    }
    return it->second.get<unsigned>();
}

} // namespace

std::string_view lightDriverName(LightDriver driver) {
    for (const auto& [d, name] : kDrivers)
        if (d == driver) return name;
    return "?";
}

Expected<LightDriverOptions> lightDriverFrom(const SettingMap& values) {
    LightDriverOptions o;
    if (auto it = values.find("light.driver"); it != values.end()) {
        bool known = false;
        for (const auto& [d, name] : kDrivers) {
            if (it->second.is_string() && it->second.get<std::string>() == name) {
                o.driver = d;
                known = true;
            }
        }
        if (!known) return invalidArgument("light.driver must be one of auto, none, simulated, gpio, pwm");
    }
    if (auto it = values.find("light.gpio_chip"); it != values.end()) {
        if (!it->second.is_string() || it->second.get<std::string>().empty())
            return invalidArgument("light.gpio_chip must be a chip name");
        o.gpio.chip = it->second.get<std::string>();
    }
    auto line = unsignedIn(values, "light.gpio_line", o.gpio.offset, 1023);
    if (!line) return line.error();
    o.gpio.offset = *line;
    if (auto it = values.find("light.gpio_active_low"); it != values.end()) {
        if (!it->second.is_boolean()) return invalidArgument("light.gpio_active_low must be true or false");
        o.gpio.active_low = it->second.get<bool>();
    }
    auto chip = unsignedIn(values, "light.pwm_chip", o.pwm.chip, 63);
    if (!chip) return chip.error();
    o.pwm.chip = *chip;
    auto channel = unsignedIn(values, "light.pwm_channel", o.pwm.channel, 63);
    if (!channel) return channel.error();
    o.pwm.channel = *channel;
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
