// The simulated 940 nm fill light: it keeps its state and counts its pulses, and tells the
// simulated camera how much of its light reaches the sensor during an exposure.
// Thread-safety: thread-safe. The control loop applies states while the simulated camera's capture
// thread reads them (illumination(), onExposureStart()).
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>

#include "server/light/fill_light.hpp"

namespace fima::server {

class SimulatedLight final : public FillLight {
  public:
    SimulatedLight() = default;

    [[nodiscard]] std::string id() const override { return "simulated-light"; }
    // Errors: validateLightState()'s (the light keeps its last state).
    [[nodiscard]] Status apply(const LightState& state) override;
    [[nodiscard]] LightState state() const override;
    void onExposureStart() override;

    // The share of full light (0..1) over an exposure of `exposure`: 0 when off; the brightness
    // when steady; the brightness times the pulse's share of the exposure when strobed (a pulse
    // longer than the exposure is cut by it).
    [[nodiscard]] double illumination(std::chrono::microseconds exposure) const;
    [[nodiscard]] std::uint64_t pulses() const;

  private:
    mutable std::mutex mutex_;
    LightState state_{false, 1.0, false, std::chrono::microseconds{0}};
    std::uint64_t pulses_ = 0;
};

} // namespace fima::server
