// `fima eval pose`: is a pose the reader reports valid ever wrong? (docs/pose.md "When a pose is
// valid"). Renders docking approaches (sequences, posed frame after frame by the same pose stage as
// the server's pipeline: seeding, tracked reads, the validity rule) and single views (each posed
// alone) at 100-250 mm under the camera conditions a plant has on a bad day: the visible-light
// camera with the room light off, the infrared camera with a failed or weak fill light, a worn
// low-contrast print, heavy sensor noise, and the infrared camera as it should be. Each frame is
// read by the reader FiMa ships (every read path, a registry of ~2000 payloads) and posed with the
// camera model's exact intrinsics; every valid pose is compared with the truth: the pattern's pose
// (mm, degrees) and the docking output a controller steers by (the docking evaluation's station).
// Thread-safety: pure functions over value types; reentrant.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/expected.hpp"
#include "core/detect/detection.hpp"
#include "core/detect/image_quality.hpp"
#include "core/pose/pose_stage.hpp"

namespace fima::eval {

enum class Lighting : std::uint8_t {
    Infrared,         // the infrared camera with its fill light, as it should be
    VisibleLightsOff, // a visible-light camera with the room light off (3% of it, gain up to 8x)
    FillLightWeak,    // the infrared camera, its fill light giving a quarter of its light
    FillLightFailed,  // the infrared camera, its fill light dead: only the room light's 1% leak
    LowContrast,      // a worn or fogged print: ink at 45-65% of the paper's reflectance
    HeavyNoise,       // 8-24 grey levels of read noise (a hot sensor, a failing cable)
};
inline constexpr std::array<Lighting, 6> kLightings{Lighting::Infrared,      Lighting::VisibleLightsOff,
                                                    Lighting::FillLightWeak, Lighting::FillLightFailed,
                                                    Lighting::LowContrast,   Lighting::HeavyNoise};
// "infrared", "visible-lights-off", "fill-light-weak", "fill-light-failed", "low-contrast", "heavy-noise".
[[nodiscard]] std::string_view lightingKey(Lighting l);
[[nodiscard]] std::optional<Lighting> lightingFromKey(std::string_view key);

struct PoseValiditySpec {
    std::uint32_t seed = 2023;
    int sequences = 4;             // approaches per lighting, 250 -> 100 mm
    int frames_per_sequence = 120; // frames of each (2 s at 60 Hz)
    int single_views = 120;        // single views per lighting, 100-250 mm, posed alone
    int workers = 0;               // threads (0: one per core); results do not depend on it
    std::vector<Lighting> lightings{kLightings.begin(), kLightings.end()};
    pose::PoseStageOptions poser; // the rule under test (defaults: the reader's)
    // What counts as wrong: a valid pose further than this from the truth.
    double max_error_mm = 5;
    double max_error_deg = 3;
    // A valid docking output further off than this is wrong: 4 of the default docking limits'
    // standard deviations (pose::DockingLimits).
    double max_docking_x_mm = 10, max_docking_y_mm = 20, max_docking_theta_deg = 3;
};
[[nodiscard]] Status validate(const PoseValiditySpec& spec);

// The pose stage's options with the validity rule off: a pose is valid when its corners fit
// (RMS within 3 px) and it has 4 of them, the docking output whenever the pose is, no track ever
// disagrees. What the reader reported before the rule, for comparison (`fima eval pose --rule off`).
[[nodiscard]] pose::PoseStageOptions ruleOff();

// One frame of the run.
struct PoseSample {
    Lighting lighting = Lighting::Infrared;
    bool sequence = false; // a frame of an approach, or a single view
    int group = 0;         // the approach, or the view
    int frame = 0;         // frame of the approach (0 for a view)
    double distance_mm = 0;
    double white = 0;             // grey level of the print's white at the centre (before noise)
    double noise = 0;             // read noise, grey levels
    detect::ImageQuality quality; // as the server measures it (core/detect/image_quality.hpp)
    bool read = false;
    detect::ReadBy read_by = detect::ReadBy::None;
    int submarkers = 0; // sub-markers found
    pose::PoseEstimate pose;
    double error_mm = 0, error_deg = 0;                         // pattern pose against the truth (valid or not)
    double dock_dx_mm = 0, dock_dy_mm = 0, dock_dtheta_deg = 0; // docking output against the truth's
    double dock_sd_x_mm = 0, dock_sd_y_mm = 0, dock_sd_theta_deg = 0;
    bool docking_valid = false;
};

struct PoseValidityRow {
    Lighting lighting = Lighting::Infrared;
    bool sequence = false;
    int frames = 0, read = 0, valid = 0;
    int wrong = 0; // valid, but beyond max_error_mm or max_error_deg
    int docking_valid = 0;
    int wrong_docking = 0;                      // docking valid, but off by more than the spec's max_docking_*
    double p95_error_mm = 0, p95_error_deg = 0; // over the valid poses
    double max_error_mm = 0, max_error_deg = 0;
};

struct PoseValidityRun {
    std::vector<PoseSample> samples;
    std::vector<PoseValidityRow> rows; // per lighting: approaches, then single views
};

[[nodiscard]] Expected<PoseValidityRun> runPoseValidity(const PoseValiditySpec& spec);

[[nodiscard]] std::vector<PoseValidityRow> summarisePoseValidity(const std::vector<PoseSample>& samples,
                                                                 const PoseValiditySpec& spec);
[[nodiscard]] std::string poseValidityMarkdown(const std::vector<PoseValidityRow>& rows, const PoseValiditySpec& spec);
[[nodiscard]] std::string poseSamplesCsv(const std::vector<PoseSample>& samples);

} // namespace fima::eval
