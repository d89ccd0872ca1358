// Which intrinsics the pose uses for the camera's image size now (docs/pose.md §2): a replay's own
// calibration.json; else the store's active calibration, if it was made for this image size
// (otherwise no pose, and why: the Modbus fault bit and the status say it); else, for the
// simulated camera, its own model at this size; else no pose.
// Thread-safety: a function of values.
#pragma once

#include <optional>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core/types.hpp>

#include "core/pose/pose.hpp"
#include "core/sim/scene.hpp"
#include "server/store/store.hpp"

namespace fima::server {

struct IntrinsicsSources {
    std::optional<nlohmann::json> replay_calibration; // a replay folder's calibration.json (validated)
    std::optional<CalibrationRecord> active;          // the store's active calibration
    std::optional<sim::CameraModel> simulated;        // the simulated camera's model at its size now
    std::optional<cv::Size> image_size;               // the camera's format, when known
};

struct IntrinsicsChoice {
    std::optional<pose::CameraIntrinsics> camera; // empty: no pose
    std::optional<cv::Size> image_size;           // the size `camera` was made for (empty: any)
    // `camera` as a calibration file (the recorder saves it beside each recording: a replay of it
    // gives the same poses); empty with `camera`.
    std::optional<nlohmann::json> calibration_file;
    std::string problem;   // why frames get no pose (empty: they get one)
    bool mismatch = false; // the active calibration was made for another image size (a fault)
};

[[nodiscard]] IntrinsicsChoice chooseIntrinsics(const IntrinsicsSources& sources);

} // namespace fima::server
