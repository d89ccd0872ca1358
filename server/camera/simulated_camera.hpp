// The simulated infrared camera (the embedded default of `fima serve`): a DAH pattern on a docking
// approach (far, offset and turned, to near and square, and back), rendered in real time at the
// configured rate through core/sim's camera model, lit by a SimulatedLight.
//
// Fast enough for 60 fps at 1280x720 on one core (docs/camera-and-light.md has the figure): the
// expensive part is done once at open(): the print rasterised with its card into a mip pyramid of
// reflectance, the background, the light's fall-off map and a bank of sensor noise. Each frame
// then warps one pyramid level into the region the card covers (at 2x, area-averaged down), and
// applies exposure, gain, the light's brightness and 1/d^2, fall-off and noise in one pass:
//   level = 255 x R x (exposure / reference_exposure) x gain
//               x (ambient + light x (reference_distance / d)^2 x falloff(x, y)) + noise x gain
// No light and no ambient gives a dark frame. The lens is a pinhole (distortion is refused).
//
// Thread-safety: thread-bound (FrameSource). The light is borrowed and read from the grab() thread
// (SimulatedLight is thread-safe).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "server/camera/frame_source.hpp"
#include "server/camera/pacing.hpp"
#include "server/light/simulated_light.hpp"

namespace fima::server {

// The approach the robot drives, over and over: `approach_s` from far to near (smoothly), a
// dwell, the same way back, a dwell.
struct ApproachPath {
    double far_mm = 300; // the far end of the docking range for a 50 mm pattern (docs/detector.md)
    double near_mm = 120;
    cv::Vec2d far_offset_mm{40, 10}; // lateral offset at the far end (none at the near end)
    double far_yaw_deg = 25;         // the pattern turned about its vertical axis at the far end
    double far_pitch_deg = -8;
    double approach_s = 5;
    double dwell_s = 1;
};

struct SimulatedCameraOptions {
    sim::CameraModel camera; // 1280x720, the paper's 93° lens
    std::string payload = "DAH-pattern";
    double marker_size_mm = 50;
    ApproachPath path;
    double fps = 60;
    bool paced = true; // real time; false: as fast as grab() is called
    double exposure_us = 1000;
    double gain = 1;                     // analogue gain, 1..256 (0..48 dB); CameraSettings::gain_db sets it in dB
    double reference_exposure_us = 1000; // exposure at which full light at the reference distance
    double reference_distance_mm = 300;  // brings reflectance 1 to grey 255
    double ambient = 0.02;               // light there without the fill light, share of full
    sim::ImagingOptions imaging = defaultImaging();
    double card_margin_mm = 8;

    [[nodiscard]] static sim::ImagingOptions defaultImaging() {
        sim::ImagingOptions o;
        o.falloff = 0.35;
        o.blur_sigma_px = 0.6;
        o.noise_sigma = 2.0;
        return o;
    }
};

// Errors: the camera's (validateCamera, or lens distortion), a rate, exposure, gain, distance or
// path out of range (also: a path that takes the pattern out of view).
[[nodiscard]] Status validate(const SimulatedCameraOptions& options);

class SimulatedCamera final : public FrameSource {
  public:
    struct Counters {
        std::uint64_t frames = 0;
        std::uint64_t late = 0; // frames skipped because grab() came too late to render them on time
    };

    // `light` is borrowed and must outlive the camera; null: no fill light (ambient only).
    SimulatedCamera(SimulatedCameraOptions options, SimulatedLight* light, PacingClock clock = PacingClock::system());
    ~SimulatedCamera() override = default;
    SimulatedCamera(const SimulatedCamera&) = delete;
    SimulatedCamera& operator=(const SimulatedCamera&) = delete;
    SimulatedCamera(SimulatedCamera&&) = delete;
    SimulatedCamera& operator=(SimulatedCamera&&) = delete;

    [[nodiscard]] std::string id() const override { return "simulated"; }
    // Validates, builds the marker and renders what is rendered once. Errors: validate()'s, the
    // payload's (buildMarker).
    [[nodiscard]] Status open() override;
    void close() override { open_ = false; }
    [[nodiscard]] bool isOpen() const override { return open_; }
    // Paced: waits for the frame's time (Timeout if it lies beyond `timeout`). The frame's
    // metadata holds the settings it was taken with and its truth: "exposure_us", "gain",
    // "light" (the light's share over the exposure), "distance_mm", "pattern_corners" (px).
    [[nodiscard]] GrabResult grab(std::chrono::milliseconds timeout) override;
    // Exposure, gain (gain or gain_db: 10^(dB/20)) and rate at once; a new size scales the
    // camera model (and re-renders).
    [[nodiscard]] Status apply(const CameraSettings& settings) override;
    [[nodiscard]] CameraSettings current() const override;

    [[nodiscard]] const Counters& counters() const { return counters_; }
    // The camera model in use (scaled by apply() with a new size): its exact intrinsics.
    [[nodiscard]] const sim::CameraModel& model() const { return options_.camera; }
    // The frame at simulated time `t_s` of the approach, unpaced and not counted (tests, bench).
    [[nodiscard]] Expected<Frame> renderAt(double t_s);
    // The pose at simulated time `t_s` and its distance.
    [[nodiscard]] sim::Pose poseAt(double t_s) const;

  private:
    Status prepare();
    void renderInto(const sim::Pose& pose, Frame& frame);

    SimulatedCameraOptions options_;
    SimulatedLight* light_;
    PacingClock clock_;
    bool open_ = false;
    std::optional<marker::Marker> marker_;
    std::vector<cv::Mat> levels_; // reflectance x 255 of the card, each half the one before
    cv::Matx33d world_to_level0_; // marker world mm -> level-0 texture px
    double level0_px_per_mm_ = 0;
    cv::Mat background_;           // reflectance x 255, CV_8UC1
    cv::Mat falloff_;              // CV_32F, the light's share at each pixel (1 at the centre)
    std::vector<float> noise_;     // unit Gaussian, longer than a frame: read at a random offset
    cv::Mat base_, super_, small_; // per-frame buffers
    cv::RNG rng_;
    SteadyClock::time_point start_{};
    std::uint64_t sequence_ = 0;
    std::uint64_t base_sequence_ = 0; // the frame at start_ (the rate may change while open)
    double base_time_s_ = 0;          // its simulated time
    Counters counters_;
};

} // namespace fima::server
