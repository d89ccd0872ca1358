#include "server/service/camera_selection.hpp"

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/calib/calibration.hpp"
#include "core/common/bounded_json.hpp"
#include "server/camera/replay_source.hpp"
#include "server/camera/v4l2_camera.hpp"
#include "server/light/light_driver.hpp"
#include "server/light/simulated_light.hpp"

namespace fima::server {
namespace {

// A replay folder's calibration.json, if it holds one: JSON within the limits (nested at most 64
// deep, 16 MiB) and a valid calibration.
Expected<std::optional<nlohmann::json>> readReplayCalibration(const std::filesystem::path& folder) {
    const std::filesystem::path file = folder / "calibration.json";
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec)) return std::optional<nlohmann::json>();
    std::ifstream in(file);
    std::stringstream text;
    text << in.rdbuf();
    if (!in) return ioError("replay: cannot read " + file.string());
    auto json = parseBoundedJson(text.str());
    if (!json) {
        const std::string& why = json.error().message;
        return invalidArgument("replay: " + file.string() + (isJsonLimitError(why) ? ": " + why : " is not JSON"));
    }
    if (auto cal = calib::calibrationFromJson(*json); !cal)
        return invalidArgument("replay: calibration.json: " + cal.error().message);
    return std::optional<nlohmann::json>(std::move(*json));
}

} // namespace

Expected<CameraSetup> selectCamera(const CameraRequest& request, const Store& store, const SelectionLog& log) {
    namespace setting = server::setting;
    CameraSetup setup;
    const std::string& camera = request.camera;
    const bool simulated = camera == "sim" || camera.empty();
    auto stored = store.settings(request.number);
    auto driver = stored ? lightDriverFrom(*stored) : Expected<LightDriverOptions>(stored.error());
    if (!driver) {
        log(EventLevel::Warning, "light", "stored light settings unusable: " + driver.error().message);
        driver = LightDriverOptions{};
    }
    setup.light_driver = std::string(lightDriverName(driver->driver));
    const bool simulated_light =
        driver->driver == LightDriver::Simulated || (driver->driver == LightDriver::Auto && simulated);
    if (driver->driver == LightDriver::Gpio || driver->driver == LightDriver::Pwm) {
        if (auto light = openHardwareLight(*driver); light) {
            setup.light = std::move(*light);
            log(EventLevel::Info, "light", "fill light " + setup.light->id());
        } else {
            setup.light_problem = light.error().message + ": the reader runs without a fill light";
            log(EventLevel::Error, "light", setup.light_problem);
        }
    } else if (driver->driver == LightDriver::Simulated && !simulated) {
        log(EventLevel::Warning, "light", "light.driver simulated: only the simulated camera sees a simulated light");
    }
    std::error_code ec;
    if (simulated) {
        auto light = simulated_light ? std::make_unique<SimulatedLight>() : nullptr;
        SimulatedCameraOptions o;
        o.fps = store.get(setting::kCameraFps, request.number);
        o.exposure_us = store.get(setting::kCameraExposureUs, request.number);
        auto cam = std::make_unique<SimulatedCamera>(o, light.get());
        CameraSettings size; // its model scaled to the stored size, before anything is rendered
        size.width = store.get(setting::kCameraWidth, request.number);
        size.height = store.get(setting::kCameraHeight, request.number);
        if (auto s = cam->apply(size); !s)
            log(EventLevel::Warning, "camera", "the stored size is not applied: " + s.error().message);
        setup.simulated = cam.get();
        if (light) setup.light = std::move(light);
        setup.source = std::move(cam);
    } else if (camera.starts_with("replay:") || std::filesystem::is_directory(camera, ec) ||
               (std::filesystem::is_regular_file(camera, ec) && camera.rfind("/dev/", 0) != 0)) {
        // A stored camera.device names a replay replay:<path>; the command line may give the path.
        const std::string path = camera.starts_with("replay:") ? camera.substr(7) : camera;
        ReplayOptions o;
        o.path = path;
        o.real_time = request.replay_real_time;
        o.loop = request.replay_loop;
        o.cache_bytes = request.replay_cache_bytes;
        if (auto s = validate(o); !s) return s.error();
        auto calibration = readReplayCalibration(path);
        if (!calibration) return calibration.error();
        setup.replay_calibration = std::move(*calibration);
        setup.source = std::make_unique<ReplaySource>(o);
        setup.replay = true;
    } else {
        V4l2Options o;
        o.device = camera;
        o.width = store.get(setting::kCameraWidth, request.number);
        o.height = store.get(setting::kCameraHeight, request.number);
        o.fps = store.get(setting::kCameraFps, request.number);
        o.exposure_us = store.get(setting::kCameraExposureUs, request.number);
        o.gain_db = store.get(setting::kCameraGainDb, request.number);
        // A GPIO light strobes at each exposure start where the driver sends frame-sync events.
        if (driver->driver == LightDriver::Gpio) o.frame_sync_light = setup.light.get();
        setup.source = std::make_unique<V4l2Camera>(o);
    }
    return setup;
}

} // namespace fima::server
