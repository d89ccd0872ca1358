// A 940 nm fill light switched by one GPIO line (through a MOSFET or the LED driver's enable
// input): on/off, or a pulse of `strobe_width` at each exposure start. The line is driven through
// libgpiod 1.6 (the character device /dev/gpiochipN); GpioLine is the seam tests replace.
// Thread-safety: GpioLight is thread-safe: the control loop applies states while the capture
// thread calls onExposureStart(); a strobe pulse is ended by a worker thread of its own.
#pragma once

#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "core/common/expected.hpp"
#include "server/light/fill_light.hpp"

namespace fima::server {

// One requested output line. Thread-safety: thread-bound (GpioLight serialises its calls).
class GpioLine {
  public:
    virtual ~GpioLine() = default;
    GpioLine() = default;
    GpioLine(const GpioLine&) = delete;
    GpioLine& operator=(const GpioLine&) = delete;
    GpioLine(GpioLine&&) = delete;
    GpioLine& operator=(GpioLine&&) = delete;
    [[nodiscard]] virtual std::string name() const = 0;
    // Drives the line's logical value (1 = light on, whatever the line's polarity).
    [[nodiscard]] virtual Status set(bool on) = 0;
};

struct GpioLineOptions {
    std::string chip = "gpiochip0"; // a name, a path (/dev/gpiochip0), a number or a label
    unsigned offset = 0;            // the line's offset on that chip
    bool active_low = false;        // the driver lights on a low level
    std::string consumer = "fima-fill-light";
};

// Requests the line as an output, driven inactive (light off). Errors: no such chip, an offset
// past the chip's lines, a line already in use (with its consumer's name), no permission.
[[nodiscard]] Expected<std::unique_ptr<GpioLine>> openGpioLine(const GpioLineOptions& options);

class GpioLight final : public FillLight {
  public:
    explicit GpioLight(std::unique_ptr<GpioLine> line);
    ~GpioLight() override;
    GpioLight(const GpioLight&) = delete;
    GpioLight& operator=(const GpioLight&) = delete;
    GpioLight(GpioLight&&) = delete;
    GpioLight& operator=(GpioLight&&) = delete;

    [[nodiscard]] std::string id() const override;
    // Errors: validateLightState()'s; a brightness other than 1 while on (a GPIO line cannot dim:
    // use a PWM light); the line refusing the new level.
    [[nodiscard]] Status apply(const LightState& state) override;
    [[nodiscard]] LightState state() const override;
    // Strobe mode: raises the line now and lowers it `strobe_width` later. A call while a pulse
    // is high restarts the pulse. Steady or off: nothing.
    void onExposureStart() override;

    // Pulses started, and line writes that failed (a failing line must not stop the capture).
    [[nodiscard]] std::uint64_t pulses() const;
    [[nodiscard]] std::uint64_t lineErrors() const;

  private:
    void pulseLoop(const std::stop_token& stop);
    Status setLine(bool on);

    std::unique_ptr<GpioLine> line_;
    mutable std::mutex mutex_;
    std::condition_variable_any wake_;
    LightState state_{false, 1.0, false, std::chrono::microseconds{0}};
    bool pulse_high_ = false;
    std::chrono::steady_clock::time_point pulse_end_{};
    std::uint64_t pulses_ = 0;
    std::uint64_t line_errors_ = 0;
    std::jthread worker_; // last: it stops (and joins) before the members it uses go
};

} // namespace fima::server
