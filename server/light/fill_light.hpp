// The 940 nm fill light next to the camera: a small interface with one backend per way of driving
// it (a GPIO line through libgpiod for on/off and exposure strobe, a sysfs PWM channel for
// brightness, and a simulated light that the simulated camera sees).
// Thread-safety: thread-bound; the pipeline's control loop owns it.
#pragma once

#include <chrono>
#include <string>

#include "core/common/expected.hpp"

namespace fima::server {

struct LightState {
    bool enabled = false;
    double brightness = 1.0; // 0..1 of full power (PWM duty), 1 where brightness is not adjustable
    bool strobe = false;     // pulsed with each exposure instead of steady
    std::chrono::microseconds strobe_width{0};
};

class FillLight {
  public:
    virtual ~FillLight() = default;
    FillLight() = default;
    FillLight(const FillLight&) = delete;
    FillLight& operator=(const FillLight&) = delete;
    FillLight(FillLight&&) = delete;
    FillLight& operator=(FillLight&&) = delete;

    [[nodiscard]] virtual std::string id() const = 0;
    // Applies `state`; errors say which part the hardware refused (the light keeps its last state).
    [[nodiscard]] virtual Status apply(const LightState& state) = 0;
    [[nodiscard]] virtual LightState state() const = 0;
    // Called at the start of each exposure by sources that know it (strobe synchronisation).
    virtual void onExposureStart() {}
};

} // namespace fima::server
