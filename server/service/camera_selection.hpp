// Which camera and fill light the service runs with, for each of its cameras (docs/deploy.md §3,
// docs/store.md §3): the camera named on the command line or in camera.device ("sim" or empty: the simulated IR camera
// at the stored size and rate; a folder or a file outside /dev: a replay, with the folder's own
// calibration.json when it holds one; anything else: a V4L2 device at the stored format), and the
// light light.driver names. A GPIO or PWM light that cannot be opened is no reason to stop: the
// service runs without one and `light_problem` says why.
// Thread-safety: a function (it opens the light, not the camera).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "server/camera/frame_source.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/light/fill_light.hpp"
#include "server/store/store.hpp"

namespace fima::server {

struct CameraRequest {
    std::string camera; // "sim" or empty, a V4L2 device, a replay folder or video file (replay:<path> too)
    bool replay_real_time = true;
    bool replay_loop = false;
    std::uint64_t replay_cache_bytes = 0; // ReplayOptions::cache_bytes
    int number = 1; // which camera: whose settings (camera.*, light.*: each camera has its own, docs/store.md)
};

struct CameraSetup {
    std::unique_ptr<FillLight> light; // null: no fill light; declared first: the camera may borrow it
    std::unique_ptr<FrameSource> source;
    SimulatedCamera* simulated = nullptr; // `source`, when simulated (its model: exact intrinsics)
    bool replay = false;
    std::optional<nlohmann::json> replay_calibration; // a replay folder's calibration.json, validated
    std::string light_driver;                         // light.driver as read
    std::string light_problem;                        // why the configured light is not driven
};

using SelectionLog = std::function<void(EventLevel, const std::string& source, const std::string& message)>;

// Errors: a replay that cannot be used (options out of range, a calibration.json that is not a
// valid calibration or beyond the JSON limits).
[[nodiscard]] Expected<CameraSetup> selectCamera(const CameraRequest& request, const Store& store,
                                                 const SelectionLog& log);

} // namespace fima::server
