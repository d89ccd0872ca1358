#include "eval/camera_model.hpp"

#include <algorithm>
#include <cmath>

namespace fima::eval {

sim::SceneOptions drawImaging(const CameraSetup& setup, double distance_mm, std::mt19937& rng) {
    std::uniform_real_distribution<double> u(0, 1);
    sim::SceneOptions o;
    // Light reaching the sensor, relative to what auto-exposure aims at with gain 1: the fill light
    // (and a trace of the room light through the band-pass filter), or the room light alone.
    double light = 1.0;
    if (setup.visible) {
        light = setup.room_light ? 1.0 : kLightsOffShare;
        o.fill_reference_mm = 0; // room light: no inverse-square fall-off from the camera
        o.fill_share = 1.0;
        o.falloff = 0.1 * u(rng);
        o.light_gradient = 0.8 * (u(rng) - 0.5); // windows and lamps light the scene unevenly
    } else {
        const double leak = setup.room_light ? setup.band_pass_leak : 0.0;
        const double fill = std::clamp(setup.fill_light, 0.0, 1.0);
        light = std::max(fill + leak, 1e-3); // 1 (gain 1) with the fill light at its rating
        o.fill_reference_mm = distance_mm;   // auto-exposure meters the marker
        o.fill_share = fill / light;
        o.ambient = leak / light;
        o.falloff = 0.1 + 0.3 * u(rng); // the LED's beam is narrower than the lens's view
        o.light_gradient = 0.2 * (u(rng) - 0.5);
        o.background_range_mm = distance_mm * (1.1 + 1.4 * u(rng)); // the wall or cage close behind
    }
    // Auto-exposure: the gain makes up for missing light up to its limit; what it amplifies, it
    // amplifies with the sensor's noise.
    const double gain = std::clamp(1.0 / light, 1.0, setup.max_gain);
    const double target = 150 + 80 * u(rng); // grey of white paper that the exposure loop settles on
    o.exposure = target * std::min(1.0, light * gain) * (0.8 + 0.35 * u(rng));
    o.vignetting = 0.3 + 0.4 * u(rng);
    o.noise_sigma = (1.0 + 2.5 * u(rng)) * gain;
    o.shot_noise = (0.02 + 0.08 * u(rng)) * gain;
    // Defocus grows away from the focus distance (thin lens: with 1/d); motion blur of a slowly
    // moving robot in 60% of the views.
    o.blur_sigma_px = 0.3 + 0.4 * u(rng) + 70.0 * std::abs(1.0 / distance_mm - 1.0 / setup.focus_mm);
    if (u(rng) < 0.6) {
        o.motion_blur_px = 1.0 + 2.0 * u(rng);
        o.motion_blur_deg = 180 * u(rng);
    }
    o.gamma = 0.9 + 0.4 * u(rng);
    o.paper_reflectance = 0.75 + 0.15 * u(rng);
    // Toner absorbs 940 nm; a fifth of the prints are worn or printed with a paler ink.
    o.ink_reflectance = u(rng) < 0.2 ? 0.25 + 0.1 * u(rng) : 0.04 + 0.08 * u(rng);
    o.background_reflectance = 0.25 + 0.4 * u(rng);
    o.supersample = 2; // anti-aliasing enough for edges at the sensor's pixel (3 costs twice the time)
    return o;
}

} // namespace fima::eval
