// A 940 nm fill light dimmed by a PWM channel through sysfs (/sys/class/pwm/pwmchipN/pwmM: the
// channel is exported, then its period, duty_cycle and enable are written). The sysfs root is a
// parameter so the tests run against a directory tree of their own.
// Thread-safety: thread-bound; the pipeline's control loop owns it.
#pragma once

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>

#include "core/common/expected.hpp"
#include "server/light/fill_light.hpp"

namespace fima::server {

struct PwmOptions {
    std::filesystem::path root = "/sys/class/pwm";
    unsigned chip = 0;                           // pwmchipN
    unsigned channel = 0;                        // pwmM on that chip
    std::chrono::nanoseconds period{50000};      // 20 kHz: above what the eye or a rolling shutter resolves
    std::chrono::milliseconds export_wait{1000}; // how long a newly exported channel may take to appear (udev)
};

class PwmLight final : public FillLight {
  public:
    // Exports the channel where needed, switches it off and sets its period (duty 0 first, so the
    // kernel never sees a duty longer than the period). Errors: no such chip under the root, a
    // channel past the chip's npwm, an export that never appears, a period out of 1 µs..1 s, a
    // sysfs file that cannot be written (the kernel's errno, EACCES with a hint at permissions).
    [[nodiscard]] static Expected<std::unique_ptr<PwmLight>> open(const PwmOptions& options);
    ~PwmLight() override;
    PwmLight(const PwmLight&) = delete;
    PwmLight& operator=(const PwmLight&) = delete;
    PwmLight(PwmLight&&) = delete;
    PwmLight& operator=(PwmLight&&) = delete;

    [[nodiscard]] std::string id() const override;
    // Writes duty_cycle = brightness x period, then enable. Errors: validateLightState()'s, strobe
    // (a PWM channel is not synchronised to the camera: use a GPIO light), a sysfs write refused.
    [[nodiscard]] Status apply(const LightState& state) override;
    [[nodiscard]] LightState state() const override { return state_; }
    [[nodiscard]] std::chrono::nanoseconds dutyCycle() const { return duty_; }

  private:
    PwmLight(PwmOptions options, std::filesystem::path channel_dir);
    Status write(const std::string& file, const std::string& value) const;

    PwmOptions options_;
    std::filesystem::path dir_;
    LightState state_{false, 1.0, false, std::chrono::microseconds{0}};
    std::chrono::nanoseconds duty_{0};
};

// Writes `value` and a newline to `file` (a sysfs attribute). Errors name the file and errno.
[[nodiscard]] Status writeSysfs(const std::filesystem::path& file, const std::string& value);
// Reads a sysfs attribute holding one non-negative integer. Errors: unreadable, not a number.
[[nodiscard]] Expected<long long> readSysfsInt(const std::filesystem::path& file);

} // namespace fima::server
