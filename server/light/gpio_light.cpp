#include "server/light/gpio_light.hpp"

#include <cerrno>
#include <system_error>

#include <gpiod.h>

#include "server/light/light_state.hpp"

namespace fima::server {
namespace {

// A line requested through libgpiod 1.6's C API, released with its chip.
class LibgpiodLine final : public GpioLine {
  public:
    LibgpiodLine(gpiod_chip* chip, gpiod_line* line, std::string name)
        : chip_(chip), line_(line), name_(std::move(name)) {}
    ~LibgpiodLine() override {
        gpiod_line_release(line_);
        gpiod_chip_close(chip_);
    }
    LibgpiodLine(const LibgpiodLine&) = delete;
    LibgpiodLine& operator=(const LibgpiodLine&) = delete;
    LibgpiodLine(LibgpiodLine&&) = delete;
    LibgpiodLine& operator=(LibgpiodLine&&) = delete;

    [[nodiscard]] std::string name() const override { return name_; }
    [[nodiscard]] Status set(bool on) override {
        if (gpiod_line_set_value(line_, on ? 1 : 0) < 0) {
            return ioError("GPIO " + name_ + ": setting the line failed: " + std::generic_category().message(errno));
        }
        return Done{};
    }

  private:
    gpiod_chip* chip_;
    gpiod_line* line_;
    std::string name_;
};

} // namespace

Expected<std::unique_ptr<GpioLine>> openGpioLine(const GpioLineOptions& o) {
    if (o.chip.empty()) return invalidArgument("GPIO chip is empty");
    if (o.consumer.empty()) return invalidArgument("GPIO consumer name is empty");
    gpiod_chip* chip = gpiod_chip_open_lookup(o.chip.c_str());
    if (chip == nullptr) {
        const int e = errno;
        if (e == EACCES || e == EPERM) {
            return ioError("permission denied opening GPIO chip '" + o.chip +
                           "': the service user needs the 'gpio' group or a udev rule (docs/camera-and-light.md)");
        }
        return ioError("no GPIO chip '" + o.chip + "' (see gpiodetect): " + std::generic_category().message(e));
    }
    const std::string name = std::string(gpiod_chip_name(chip)) + " line " + std::to_string(o.offset);
    const unsigned lines = gpiod_chip_num_lines(chip);
    if (o.offset >= lines) {
        gpiod_chip_close(chip);
        return invalidArgument("GPIO " + name + " does not exist: the chip has " + std::to_string(lines) + " lines");
    }
    gpiod_line* line = gpiod_chip_get_line(chip, o.offset);
    if (line == nullptr) {
        const int e = errno;
        gpiod_chip_close(chip);
        return ioError("GPIO " + name + ": " + std::generic_category().message(e));
    }
    const int flags = o.active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
    if (gpiod_line_request_output_flags(line, o.consumer.c_str(), flags, 0) < 0) {
        const int e = errno;
        std::string why = std::generic_category().message(e);
        if (e == EBUSY) {
            const char* user = gpiod_line_consumer(line);
            why = std::string("in use by '") + (user != nullptr ? user : "another program") + "'";
        }
        gpiod_chip_close(chip);
        return ioError("GPIO " + name + " cannot be requested as an output: " + why);
    }
    return std::unique_ptr<GpioLine>(std::make_unique<LibgpiodLine>(chip, line, name));
}

GpioLight::GpioLight(std::unique_ptr<GpioLine> line)
    : line_(std::move(line)), worker_([this](const std::stop_token& stop) { pulseLoop(stop); }) {}

GpioLight::~GpioLight() {
    worker_.request_stop();
    wake_.notify_all();
    worker_.join();
    (void)line_->set(false); // leave the light off
}

std::string GpioLight::id() const { return "gpio:" + line_->name(); }

Status GpioLight::setLine(bool on) {
    auto s = line_->set(on);
    if (!s) ++line_errors_;
    return s;
}

Status GpioLight::apply(const LightState& state) {
    if (auto valid = validateLightState(state); !valid) return valid.error();
    if (state.enabled && state.brightness != 1.0) {
        return invalidArgument("a GPIO light cannot dim (brightness must be 1): use a PWM light");
    }
    const std::lock_guard lock(mutex_);
    // Steady on drives the line high; off and strobe (between pulses) drive it low.
    const bool level = state.enabled && !state.strobe;
    if (auto s = setLine(level); !s) return s;
    state_ = state;
    state_.brightness = 1.0;
    pulse_high_ = false;
    return Done{};
}

LightState GpioLight::state() const {
    const std::lock_guard lock(mutex_);
    return state_;
}

void GpioLight::onExposureStart() {
    {
        const std::lock_guard lock(mutex_);
        if (!state_.enabled || !state_.strobe) return;
        if (!pulse_high_) {
            if (!setLine(true)) return;
            pulse_high_ = true;
        }
        pulse_end_ = std::chrono::steady_clock::now() + state_.strobe_width;
        ++pulses_;
    }
    wake_.notify_all();
}

void GpioLight::pulseLoop(const std::stop_token& stop) {
    std::unique_lock lock(mutex_);
    while (!stop.stop_requested()) {
        if (!pulse_high_) {
            wake_.wait(lock, stop, [this] { return pulse_high_; });
            continue;
        }
        const auto end = pulse_end_;
        if (wake_.wait_until(lock, stop, end, [this, end] { return !pulse_high_ || pulse_end_ != end; })) continue;
        if (stop.stop_requested()) break;
        (void)setLine(false);
        pulse_high_ = false;
    }
}

std::uint64_t GpioLight::pulses() const {
    const std::lock_guard lock(mutex_);
    return pulses_;
}

std::uint64_t GpioLight::lineErrors() const {
    const std::lock_guard lock(mutex_);
    return line_errors_;
}

} // namespace fima::server
