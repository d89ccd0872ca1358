// The reader's camera as the evaluation images it (docs/evaluation.md "Camera model"): the paper's
// infrared camera, a 1280x720 sensor behind a 940 nm band-pass filter with a 940 nm fill light
// beside the lens, or (--visible-camera) an ordinary camera with an IR-cut filter that sees only
// the room's light. Turns a view (its distance) and a random generator into the renderer's
// imaging options: fill light with its inverse-square fall-off, beam fall-off, vignetting,
// auto-exposure with a gain limit, defocus and motion blur, shot and read noise, gamma.
// Thread-safety: pure functions over value types; reentrant.
#pragma once

#include <random>

#include "core/sim/scene.hpp"

namespace fima::eval {

struct CameraSetup {
    sim::CameraModel geometry;    // 1280x720, f = 600 px (the paper's 93° lens)
    bool visible = false;         // true: a visible-light camera (IR-cut filter, no fill light seen)
    bool room_light = true;       // the room's lights on (the paper's light-on / light-off experiment)
    double focus_mm = 150;        // where the lens is sharpest
    double max_gain = 8;          // auto-exposure's largest analogue gain
    double band_pass_leak = 0.01; // share of the room light that passes the IR camera's filter
    // The infrared camera's fill light, as a share of its rated output: 1 as it should be, 0.25
    // a failing LED string, 0 dead (what reaches the sensor is then the room light's leak alone).
    double fill_light = 1.0;
};

// Room light reaching a visible camera with the lights off (daylight through a door, displays),
// as a share of the lights-on level.
inline constexpr double kLightsOffShare = 0.03;

// Draws the imaging of one view of a marker `distance_mm` away (the renderer's SceneOptions; the
// background, occluders and seed are left to the caller).
[[nodiscard]] sim::SceneOptions drawImaging(const CameraSetup& setup, double distance_mm, std::mt19937& rng);

} // namespace fima::eval
