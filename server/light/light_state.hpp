// Checks of a requested LightState shared by every fill-light backend.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <cmath>

#include "core/common/expected.hpp"
#include "server/light/fill_light.hpp"

namespace fima::server {

// The longest strobe pulse accepted (a frame at 10 fps).
inline constexpr std::chrono::microseconds kMaxStrobeWidth{100000};

// Errors: a brightness outside 0..1 or not finite, a strobe without a width or longer than
// kMaxStrobeWidth.
[[nodiscard]] inline Status validateLightState(const LightState& s) {
    if (!(std::isfinite(s.brightness) && s.brightness >= 0 && s.brightness <= 1)) {
        return invalidArgument("light brightness must be in 0..1");
    }
    if (s.strobe && (s.strobe_width.count() <= 0 || s.strobe_width > kMaxStrobeWidth)) {
        return invalidArgument("a strobe needs a pulse width in 1..100000 µs");
    }
    return Done{};
}

} // namespace fima::server
