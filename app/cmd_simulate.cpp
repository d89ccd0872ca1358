#include "app/cmd_simulate.hpp"

#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "app/cli_support.hpp"
#include "core/calib/calibration.hpp"
#include "server/camera/replay_source.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/light/simulated_light.hpp"

namespace fima::app {
namespace {

struct SimulateArgs {
    std::string out_dir;
    std::string payload = "DAH-pattern";
    std::string size = "50mm";
    int frames = 120;
    double fps = 60;
    double start_s = 0;
    int brightness_percent = 80;
    bool force = false;
    // The approach (server::ApproachPath; its defaults): a second camera's feed is another payload
    // on another path.
    server::ApproachPath path;
    std::vector<double> far_offset_mm{path.far_offset_mm[0], path.far_offset_mm[1]};
};

std::string frameName(int k) {
    std::string digits = std::to_string(k);
    return "frame-" + std::string(digits.size() < 6 ? 6 - digits.size() : 0, '0') + digits + ".png";
}

nlohmann::json poseJson(const sim::Pose& p) {
    nlohmann::json r = nlohmann::json::array();
    for (int i = 0; i < 3; ++i)
        r.push_back({p.rotation(i, 0), p.rotation(i, 1), p.rotation(i, 2)});
    return {{"rotation", r}, {"translation_mm", {p.translation[0], p.translation[1], p.translation[2]}}};
}

int runSimulate(const SimulateArgs& a) {
    auto size = parseLengthMm(a.size);
    if (!size) {
        printError(size.error().message);
        return kExitUsage;
    }
    server::SimulatedCameraOptions o;
    o.payload = a.payload;
    o.marker_size_mm = *size;
    o.fps = a.fps;
    o.paced = false;
    o.path = a.path;
    o.path.far_offset_mm = {a.far_offset_mm.at(0), a.far_offset_mm.at(1)};
    if (auto s = server::validate(o); !s) {
        printError(s.error().message);
        return kExitUsage;
    }
    const std::filesystem::path dir(a.out_dir);
    std::error_code ec;
    if (std::filesystem::exists(dir / server::kReplayMetadataFile, ec) && !a.force) {
        printError(a.out_dir + " already holds a replay (" + server::kReplayMetadataFile +
                   "); choose another folder or add --force");
        return kExitUsage;
    }
    std::filesystem::create_directories(dir, ec);
    if (ec) {
        printError("cannot create " + a.out_dir + ": " + ec.message());
        return kExitFailure;
    }

    server::SimulatedLight light;
    server::LightState ls;
    ls.enabled = true;
    ls.brightness = a.brightness_percent / 100.0;
    if (auto s = light.apply(ls); !s) {
        printError(s.error().message);
        return kExitUsage;
    }
    server::SimulatedCamera camera(o, &light);
    std::string lines;
    for (int k = 0; k < a.frames; ++k) {
        const double t = a.start_s + k / a.fps;
        auto frame = camera.renderAt(t);
        if (!frame) {
            printError(frame.error().message);
            return kExitUsage;
        }
        std::vector<std::uint8_t> png;
        if (!cv::imencode(".png", frame->gray, png)) {
            printError("cannot encode frame " + std::to_string(k));
            return kExitFailure;
        }
        const std::string name = frameName(k);
        if (auto s = writeFileAtomic(dir / name, png); !s) {
            printError(s.error().message);
            return kExitFailure;
        }
        nlohmann::json line = frame->metadata;
        line["file"] = name;
        line["time_ms"] = std::round(k * 1000.0 / a.fps * 1000.0) / 1000.0;
        line["truth"] = {
            {"payload", a.payload}, {"marker_size_mm", *size}, {"camera_from_marker", poseJson(camera.poseAt(t))}};
        lines += line.dump() + "\n";
    }
    Status st = writeFileAtomic(dir / server::kReplayMetadataFile, lines);
    if (st)
        st = writeFileAtomic(dir / "calibration.json",
                             calib::calibrationJson(calib::calibrationOfModel(o.camera)).dump(2) + "\n");
    if (!st) {
        printError(st.error().message);
        return kExitFailure;
    }
    std::cout << a.frames << " frames of " << o.camera.width << "x" << o.camera.height << " at " << a.fps << " fps in "
              << a.out_dir << " (" << server::kReplayMetadataFile << ", calibration.json)\n";
    return kExitOk;
}

} // namespace

void addSimulateCommand(CLI::App& app, int& exit_code) {
    auto a = std::make_shared<SimulateArgs>();
    auto* cmd = app.add_subcommand("simulate", "Write frames of the simulated IR camera's docking approach as a "
                                               "replay folder");
    cmd->footer(
        "The folder replays with `fima serve --camera DIR`: frame-NNNNNN.png, frames.jsonl (capture time and "
        "ground truth of each frame) and calibration.json (the simulated camera's exact intrinsics, for "
        "`fima detect --calib` or `fima config calibration add`). A second camera's feed is another --payload on "
        "another path (--far-mm, --near-mm, --offset-mm, --yaw-deg, --pitch-deg, --approach-s, --dwell-s).");
    cmd->add_option("--out-dir", a->out_dir, "folder to write (created if missing)")->required();
    cmd->add_option("--payload", a->payload, "the pattern's payload")->capture_default_str();
    cmd->add_option("--size", a->size, "the pattern's printed side")->capture_default_str();
    cmd->add_option("--frames", a->frames, "frames to write")->check(CLI::Range(1, 100000))->capture_default_str();
    cmd->add_option("--fps", a->fps, "camera rate")->check(CLI::Range(1.0, 1000.0))->capture_default_str();
    cmd->add_option("--start", a->start_s, "seconds into the approach of the first frame")
        ->check(CLI::Range(0.0, 1e6))
        ->capture_default_str();
    cmd->add_option("--light", a->brightness_percent, "fill-light brightness, percent")
        ->check(CLI::Range(0, 100))
        ->capture_default_str();
    cmd->add_option("--far-mm", a->path.far_mm, "the approach's far end: camera to pattern")->capture_default_str();
    cmd->add_option("--near-mm", a->path.near_mm, "the approach's near end (docked)")->capture_default_str();
    cmd->add_option("--offset-mm", a->far_offset_mm, "lateral and vertical offset at the far end, X,Y")
        ->delimiter(',')
        ->expected(2)
        ->capture_default_str();
    cmd->add_option("--yaw-deg", a->path.far_yaw_deg, "the pattern turned about its vertical axis at the far end")
        ->capture_default_str();
    cmd->add_option("--pitch-deg", a->path.far_pitch_deg, "the pattern tilted at the far end")->capture_default_str();
    cmd->add_option("--approach-s", a->path.approach_s, "seconds from the far end to the near one")
        ->capture_default_str();
    cmd->add_option("--dwell-s", a->path.dwell_s, "seconds docked before the approach starts again")
        ->capture_default_str();
    cmd->add_flag("--force", a->force, "overwrite a replay already in the folder");
    cmd->callback([a, &exit_code] { exit_code = runSimulate(*a); });
}

} // namespace fima::app
