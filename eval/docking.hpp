// `fima eval docking`: the paper's Experiments 2-4 in simulation (docs/evaluation.md "Docking").
// A differential-drive AMR drives to its station, once on its LiDAR localisation alone, once
// navigating to a pre-dock pose and then docking on FiMa-Reader's poses: each camera frame is
// rendered from the robot's true pose (the renderer and the camera model of table1), read by the
// real detector, its pose estimated by the real estimator (IPPE + LM, temporal seeding) with the
// camera model's exact calibration, and turned into the docking output the controller steers by.
// Frames arrive at the camera rate (15, 30, 60 Hz), one frame period late; odometry carries the
// last observation forward between frames. The final errors against the docked pose are kept
// per trial.
// Thread-safety: pure functions over value types; reentrant.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/common/expected.hpp"
#include "core/detect/detection.hpp"
#include "core/pose/docking.hpp"
#include "core/pose/pose.hpp"
#include "eval/camera_model.hpp"

namespace fima::eval {

struct DockingSpec {
    std::uint32_t seed = 2023;
    int trials = 500;
    // Threads running trials, each with its own detector (0: one per core). The trials and their
    // results do not depend on it: each trial draws from the seed and its own number alone.
    int workers = 0;
    double marker_size_mm = 50;
    std::string payload = "DAH-pattern";
    double camera_forward_mm = 250; // the camera's optical centre ahead of the base origin
    double camera_height_mm = 300;  // and above the floor: the marker's height
    double dock_distance_mm = 150;  // camera to marker when docked
    double predock_back_mm = 100;   // the pre-dock pose lies this far behind the docked one
    // LiDAR localisation (AMCL-grade): standard deviation of the pose the robot believes it has
    // when its navigation stops, and the navigation's stopping tolerance (uniform, +-).
    double loc_sd_mm = 10;
    double loc_sd_deg = 0.6;
    double nav_tolerance_mm = 5;
    double nav_tolerance_deg = 0.5;
    // Odometry between frames: error proportional to the motion (share of the distance, degrees per
    // degree turned).
    double odom_scale_sd = 0.01;
    double odom_turn_sd = 0.02;
    // Docking controller: stop when the estimated error is below these, give up after timeout_s.
    double stop_mm = 1.0;
    double stop_deg = 0.3;
    // ... and only on a reading whose docking standard deviations are within these (4 of them
    // within 3 mm, 10 mm, 1 degree): the controller's own limit on what the reader reports.
    double stop_sd_x_mm = 0.75;
    double stop_sd_y_mm = 2.5;
    double stop_sd_theta_deg = 0.25;
    double timeout_s = 12;
    double max_speed_mm_s = 60;
    double max_turn_deg_s = 25;
    double exposure_ms = 2; // motion blur of a frame: the motion during the exposure
    CameraSetup camera;
    // >= 0: trial `trace_trial` of each case keeps every frame it read (DockingTrial::trace), for
    // `fima eval docking --trace N`. Changes no result.
    int trace_trial = -1;
};
// Errors: counts and lengths out of range, a docked camera distance the marker does not fit at.
[[nodiscard]] Status validate(const DockingSpec& spec);

// Planar pose (mm, mm, degrees).
struct Planar {
    double x = 0;
    double y = 0;
    double theta_deg = 0;
};

// The station's geometry: the pattern at the world origin, `camera_height_mm` above the floor,
// its face towards world -x; the robot docked `camera_forward_mm + dock_distance_mm` in front of
// it, facing it. World frame: x, y on the floor, z up; robot: x forward, y left (REP-103).
[[nodiscard]] pose::DockingGeometry dockingGeometry(const DockingSpec& spec);
[[nodiscard]] Planar dockedPose(const DockingSpec& spec);
// Where the camera of a robot at `base` (world) sees the pattern.
[[nodiscard]] pose::RigidTransform cameraFromPattern(const DockingSpec& spec, const Planar& base);
// `q` in the frame of `p`, and `p` moved by `d` (in p's frame).
[[nodiscard]] Planar relativePose(const Planar& p, const Planar& q);
[[nodiscard]] Planar composePose(const Planar& p, const Planar& d);

// One frame of a traced trial: where the robot was, what the reader said, what the truth was.
struct DockingFrame {
    double t_s = 0;
    Planar truth;       // the robot's true pose in the docked frame
    bool read = false;  // the pattern was read
    bool valid = false; // ... with a valid pose and docking output: the controller takes it
    detect::ReadBy read_by = detect::ReadBy::None;
    pose::PoseEstimate pose;
    Planar docking_sd;  // the docking output's standard deviations (x, y mm; theta degrees)
    Planar target_seen; // the docked pose in the base frame at capture, as the reader saw it
    Planar target_true; // and as it was
};

struct DockingTrial {
    Planar nav_error;                // navigation alone: final true pose minus the docked pose (docked frame)
    Planar dock_error;               // with docking on FiMa-Reader poses
    int frames = 0;                  // frames rendered and read
    int read = 0;                    // frames whose pattern was read (with a valid pose)
    double time_s = 0;               // docking phase duration
    bool docked = false;             // the controller reached its stop condition before the timeout
    std::vector<DockingFrame> trace; // DockingSpec::trace_trial's only
};

// One case: `rate_hz` camera frames, the spec's camera (room light on or off, infrared or visible).
struct DockingCase {
    double rate_hz = 60;
    bool room_light = true;
};
[[nodiscard]] Expected<std::vector<DockingTrial>>
runDocking(const DockingSpec& spec, const DockingCase& c,
           const std::function<void(std::size_t, std::size_t)>& progress = {});

// A finished case saved for `fima eval docking --resume`: a first line naming the program that
// produced the trials (the CRC-32 of its file) and the settings (`key`: caseKey), then one trial
// per line, every number at full precision so that a resumed run reports what the first one
// would have.
[[nodiscard]] std::string caseKey(const DockingSpec& spec, const DockingCase& c);
[[nodiscard]] std::string caseTrialsText(const std::string& key, std::uint32_t program_crc32,
                                         const std::vector<DockingTrial>& trials);
struct SavedCase {
    std::uint32_t program_crc32 = 0;
    std::vector<DockingTrial> trials;
};
// The trials saved in `text` (whichever program saved them: the caller decides). Errors: other
// settings, not `count` trials, or a line that is not a trial.
[[nodiscard]] Expected<SavedCase> parseCaseTrials(const std::string& text, const std::string& key, int count);

// Ranges (max - min) and the improvement of docking over navigation alone: 1 - dock / nav.
struct AxisSummary {
    double nav_range = 0;
    double dock_range = 0;
    double improvement = 0; // 0.8642 for the paper's x
    double dock_sd = 0;
    double nav_sd = 0;
};
struct DockingSummary {
    AxisSummary x, y, theta;
    int trials = 0;
    int docked = 0;
    double read_share = 0; // frames read / frames
};
[[nodiscard]] DockingSummary summarise(const std::vector<DockingTrial>& trials);

// The paper's improvements (abstract): x 86.42%, y 44.7%, theta 84.21%.
inline constexpr double kPaperImprovementX = 0.8642;
inline constexpr double kPaperImprovementY = 0.447;
inline constexpr double kPaperImprovementTheta = 0.8421;

} // namespace fima::eval
