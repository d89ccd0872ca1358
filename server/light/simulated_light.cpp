#include "server/light/simulated_light.hpp"

#include <algorithm>

#include "server/light/light_state.hpp"

namespace fima::server {

Status SimulatedLight::apply(const LightState& state) {
    if (auto valid = validateLightState(state); !valid) return valid.error();
    const std::lock_guard lock(mutex_);
    state_ = state;
    return Done{};
}

LightState SimulatedLight::state() const {
    const std::lock_guard lock(mutex_);
    return state_;
}

void SimulatedLight::onExposureStart() {
    const std::lock_guard lock(mutex_);
    if (state_.enabled && state_.strobe) ++pulses_;
}

double SimulatedLight::illumination(std::chrono::microseconds exposure) const {
    const std::lock_guard lock(mutex_);
    if (!state_.enabled) return 0;
    if (!state_.strobe) return state_.brightness;
    if (exposure.count() <= 0) return 0;
    const double share = std::min(1.0, static_cast<double>(state_.strobe_width.count()) / exposure.count());
    return state_.brightness * share;
}

std::uint64_t SimulatedLight::pulses() const {
    const std::lock_guard lock(mutex_);
    return pulses_;
}

} // namespace fima::server
