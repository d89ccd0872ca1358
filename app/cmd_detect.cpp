#include "app/cmd_detect.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <memory>
#include <optional>
#include <string_view>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/cli_support.hpp"
#include "core/calib/calibration.hpp"
#include "core/common/bounded_json.hpp"
#include "core/common/csv.hpp"
#include "core/detect/detection_json.hpp"
#include "core/detect/detector.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/pose/docking.hpp"
#include "core/pose/pattern_points.hpp"
#include "core/pose/pose_json.hpp"
#include "core/pose/pose_tracker.hpp"

namespace fima::app {
namespace {

struct DetectOptions {
    std::vector<std::string> images;
    std::string kind = "dah";
    std::string dict = "tag36h10";
    bool json = false;
    std::string debug_dir;
    int id_count = marker::kDefaultIdCount;
    int max_hamming = -1;
    // Pose (DAH patterns): intrinsics from a calibration file or given directly.
    std::string calib;
    std::string intrinsics; // "fx,fy,cx,cy"
    std::string size = "50mm";
    std::string docking; // docking geometry JSON file
    bool sequence = false;
    std::string registry; // the plant's payloads, for ids+registry reads
    bool no_dm_box_alone = false;
};

// The payloads of a registry file: a station list CSV (`fima generate --csv`'s, by its .csv
// extension) or one payload per line (CR LF or LF; blank lines skipped). Errors name FILE:line.
Expected<std::vector<std::string>> registryPayloads(const std::string& file) {
    std::ifstream in(file, std::ios::binary);
    if (!in) return ioError("cannot read the registry " + file);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::vector<PayloadRow> rows;
    std::string ext = std::filesystem::path(file).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if (ext == ".csv") {
        auto csv = parsePayloadCsv(text);
        if (!csv) return invalidArgument(file + ": " + csv.error().message);
        rows = std::move(*csv);
    } else {
        std::string_view rest(text);
        if (rest.substr(0, 3) == "\xEF\xBB\xBF") rest.remove_prefix(3);
        for (int line = 1; !rest.empty(); ++line) {
            const std::size_t end = std::min(rest.find('\n'), rest.size());
            std::string_view row = rest.substr(0, end);
            rest.remove_prefix(std::min(end + 1, rest.size()));
            if (!row.empty() && row.back() == '\r') row.remove_suffix(1);
            if (!row.empty()) rows.push_back({line, std::string(row), {}});
        }
    }
    std::vector<std::string> payloads;
    payloads.reserve(rows.size());
    for (auto& row : rows) {
        if (auto valid = marker::validatePayload(row.payload); !valid) {
            return invalidArgument(file + ":" + std::to_string(row.line) + ": " + valid.error().message);
        }
        payloads.push_back(std::move(row.payload));
    }
    if (payloads.empty()) return invalidArgument(file + ": no payloads in it");
    return payloads;
}

// The registry of `file` for K, its id-pair collisions reported on stderr.
Expected<std::shared_ptr<const detect::MarkerRegistry>> loadRegistry(const std::string& file, int id_count) {
    auto payloads = registryPayloads(file);
    if (!payloads) return payloads.error();
    auto registry = detect::MarkerRegistry::build(std::move(*payloads), id_count);
    if (!registry) return registry.error();
    for (const auto& c : registry->collisions()) {
        std::string names;
        for (const auto& p : c.payloads)
            names += (names.empty() ? "'" : ", '") + p + "'";
        std::cerr << "fima: warning: " << file << ": " << names << " share the ids (" << c.ids.top_right << ", "
                  << c.ids.bottom_left << "): none of them is read by ids and registry\n";
    }
    return std::shared_ptr<const detect::MarkerRegistry>(
        std::make_shared<const detect::MarkerRegistry>(std::move(*registry)));
}

// "fx,fy,cx,cy" -> a camera matrix. Errors name the expected form.
Expected<pose::CameraIntrinsics> parseIntrinsics(const std::string& text) {
    std::vector<double> v;
    std::size_t start = 0;
    while (start <= text.size()) {
        const std::size_t end = std::min(text.find(',', start), text.size());
        const std::string part = text.substr(start, end - start);
        char* stop = nullptr;
        const double x = std::strtod(part.c_str(), &stop);
        if (part.empty() || stop != part.c_str() + part.size() || !std::isfinite(x)) {
            return invalidArgument("--intrinsics '" + text + "': expected fx,fy,cx,cy in pixels");
        }
        v.push_back(x);
        start = end + 1;
    }
    if (v.size() != 4) return invalidArgument("--intrinsics '" + text + "': expected four numbers fx,fy,cx,cy");
    if (v[0] <= 0 || v[1] <= 0) return invalidArgument("--intrinsics: the focal lengths must be positive");
    pose::CameraIntrinsics c;
    c.matrix = {v[0], 0, v[2], 0, v[1], v[3], 0, 0, 1};
    return c;
}

// The camera for poses, if any was asked for; an error if what was given is unusable.
Expected<std::optional<pose::CameraIntrinsics>> cameraFor(const DetectOptions& opt) {
    if (!opt.calib.empty() && !opt.intrinsics.empty()) {
        return invalidArgument("give --calib or --intrinsics, not both");
    }
    if (!opt.intrinsics.empty()) {
        auto c = parseIntrinsics(opt.intrinsics);
        if (!c) return c.error();
        return std::optional<pose::CameraIntrinsics>(*c);
    }
    if (opt.calib.empty()) return std::optional<pose::CameraIntrinsics>{};
    std::ifstream in(opt.calib, std::ios::binary);
    if (!in) return ioError("cannot read the calibration " + opt.calib);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    auto cal = calib::parseCalibration(text);
    if (!cal) return invalidArgument(opt.calib + ": " + cal.error().message);
    pose::CameraIntrinsics c;
    c.matrix = cal->camera_matrix;
    c.distortion = cal->distortion;
    return std::optional<pose::CameraIntrinsics>(c);
}

void printHuman(const std::string& file, const detect::DetectionResult& r, detect::DetectMode mode) {
    std::printf("%s: %.2f ms\n", file.c_str(), r.times.total_ms);
    if (mode == detect::DetectMode::Dah) {
        for (const auto& p : r.patterns) {
            std::printf("  DAH '%s' by %s, ids %d/%d, found %s%s%s%s, layout rms %.2f px\n", p.payload.c_str(),
                        std::string(detect::readByName(p.read_by)).c_str(), p.id_top_right, p.id_bottom_left,
                        (p.found & detect::kTopLeftDm) ? "TL-DM " : "",
                        (p.found & detect::kTopRightAruco) ? "TR-ArUco " : "",
                        (p.found & detect::kBottomRightDm) ? "BR-DM " : "",
                        (p.found & detect::kBottomLeftAruco) ? "BL-ArUco" : "", p.layout_rms_px);
        }
        if (r.patterns.empty()) std::printf("  no DAH pattern\n");
    } else if (mode == detect::DetectMode::Aruco) {
        for (const auto& a : r.arucos) {
            std::printf("  ArUco %d (hamming %d) at (%.1f, %.1f)\n", a.id, a.hamming, a.corners[0].x, a.corners[0].y);
        }
        if (r.arucos.empty()) std::printf("  no ArUco marker\n");
    } else {
        for (const auto& d : r.data_matrices) {
            if (d.symbol_size > 0) {
                std::printf("  Data Matrix '%s' (%dx%d)\n", d.text.c_str(), d.symbol_size, d.symbol_size);
            } else {
                std::printf("  Data Matrix '%s'\n", d.text.c_str());
            }
        }
        if (r.data_matrices.empty()) std::printf("  no Data Matrix\n");
    }
}

int runDetect(const DetectOptions& opt) {
    detect::DetectorOptions options;
    if (opt.kind == "dah") {
        options.mode = detect::DetectMode::Dah;
    } else if (opt.kind == "aruco") {
        options.mode = detect::DetectMode::Aruco;
    } else if (opt.kind == "dmbox") {
        options.mode = detect::DetectMode::DataMatrixBox;
    } else if (opt.kind == "dm") {
        options.mode = detect::DetectMode::DataMatrix;
    } else {
        printError("unknown kind '" + opt.kind + "' (use dah, aruco, dm or dmbox)");
        return kExitUsage;
    }
    auto dict = detect::ArucoDictionary::byName(opt.dict);
    if (!dict) {
        printError(dict.error().message);
        return kExitUsage;
    }
    options.dictionary = *dict;
    if (auto valid = marker::validateIdCount(opt.id_count); !valid) {
        printError(valid.error().message);
        return kExitUsage;
    }
    options.id_count = opt.id_count;
    if (opt.max_hamming >= 0) options.max_hamming = opt.max_hamming;
    options.read_dm_box_alone = !opt.no_dm_box_alone;
    if (!opt.registry.empty()) {
        auto registry = loadRegistry(opt.registry, opt.id_count);
        if (!registry) {
            printError(registry.error().message);
            return kExitUsage;
        }
        options.registry = std::move(*registry);
    }
    if (!opt.debug_dir.empty()) {
        std::error_code ec;
        std::filesystem::create_directories(opt.debug_dir, ec);
        if (ec) {
            printError("cannot create " + opt.debug_dir + ": " + ec.message());
            return kExitUsage;
        }
    }
    auto camera = cameraFor(opt);
    if (!camera) {
        printError(camera.error().message);
        return kExitUsage;
    }
    auto size_mm = parseLengthMm(opt.size);
    if (!size_mm) {
        printError("--size: " + size_mm.error().message);
        return kExitUsage;
    }
    std::optional<pose::DockingGeometry> docking;
    if (!opt.docking.empty()) {
        std::ifstream in(opt.docking, std::ios::binary);
        if (!in) {
            printError("cannot read the docking geometry " + opt.docking);
            return kExitUsage;
        }
        const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        // Within the JSON limits (nested at most 64 deep, 16 MiB) before anything is built.
        const auto j = parseBoundedJson(text);
        auto g = !j ? Expected<pose::DockingGeometry>(
                          invalidArgument(isJsonLimitError(j.error().message) ? j.error().message : "not JSON"))
                    : pose::dockingGeometryFromJson(*j);
        if (!g) {
            printError(opt.docking + ": " + g.error().message);
            return kExitUsage;
        }
        docking = *g;
    }
    pose::PoseTracker tracker;
    std::int64_t frame_index = 0;
    int failures = 0;
    for (const auto& file : opt.images) {
        auto image = readGrayImage(file);
        if (!image) {
            // The error without the file's name, which the output carries beside it.
            std::string why = image.error().message;
            if (why.rfind(file + ": ", 0) == 0) why.erase(0, file.size() + 2);
            ++failures;
            if (opt.json) {
                std::cout << nlohmann::json{{"file", file}, {"error", why}}.dump() << '\n';
            } else {
                std::cerr << "fima: " << file << ": " << why << '\n';
            }
            continue;
        }
        const cv::Mat& gray = *image;
        detect::DebugImages debug;
        const auto result = detect::detect(gray, options, opt.debug_dir.empty() ? nullptr : &debug);
        // Poses of the DAH patterns, in the order of the detections (tracked over --sequence).
        std::vector<pose::PoseEstimate> poses;
        if (*camera && options.mode == detect::DetectMode::Dah) {
            for (const auto& p : result.patterns) {
                const auto pts = pose::patternCorrespondences(p, *size_mm);
                poses.push_back(opt.sequence ? tracker.update(p.payload, frame_index, pts, **camera)
                                             : pose::estimatePose(pts, **camera));
            }
        }
        ++frame_index;
        if (opt.json) {
            nlohmann::json detections = detect::detectionsJson(result, options.mode);
            std::size_t k = 0;
            for (auto& d : detections) {
                if (d.value("type", "") != "dah" || k >= poses.size()) continue;
                d["pose"] = pose::poseJson(poses[k]);
                if (docking && poses[k].valid()) {
                    d["docking"] = pose::dockingJson(pose::dockingOutput(poses[k].camera_from_target, *docking));
                }
                ++k;
            }
            nlohmann::json j{{"file", file},
                             {"width", gray.cols},
                             {"height", gray.rows},
                             {"time_ms", result.times.total_ms},
                             {"stage_ms", detect::timesJson(result.times)},
                             {"detections", std::move(detections)}};
            std::cout << j.dump() << '\n';
        } else {
            printHuman(file, result, options.mode);
            for (const auto& e : poses) {
                if (!e.valid()) {
                    std::printf("  pose: %s\n", std::string(pose::statusName(e.status)).c_str());
                    continue;
                }
                const auto& t = e.camera_from_target.translation;
                std::printf("  pose: x %.2f y %.2f z %.2f mm, roll %.2f pitch %.2f yaw %.2f deg, rms %.2f px%s\n", t[0],
                            t[1], t[2], e.euler.roll, e.euler.pitch, e.euler.yaw, e.rms_px,
                            e.ambiguous ? " (ambiguous)" : "");
            }
        }
        const std::string stem = std::filesystem::path(file).stem().string();
        for (const auto& [name, img] : debug.images) {
            const auto path = std::filesystem::path(opt.debug_dir) / (stem + "." + name + ".png");
            if (!cv::imwrite(path.string(), img)) std::cerr << "fima: cannot write " << path.string() << '\n';
        }
    }
    return failures > 0 ? kExitFailure : kExitOk;
}

} // namespace

void addDetectCommand(CLI::App& app, int& exit_code) {
    auto opt = std::make_shared<DetectOptions>();
    auto* cmd = app.add_subcommand("detect", "Read DAH patterns (or ArUco markers, or boxed Data Matrix) in images");
    cmd->footer("Exit codes: 0 all images read (found or not); 1 an image could not be read; 2 bad options.");
    cmd->add_option("images", opt->images, "Image files (PNG, JPEG, PGM, ...)")->required();
    cmd->add_option("--kind", opt->kind, "dah, aruco, dm (bare Data Matrix) or dmbox (Data Matrix in its box)")
        ->capture_default_str();
    cmd->add_option("--dict", opt->dict,
                    "ArUco dictionary: tag36h10, tag36h11, DICT_6X6_250, DICT_ARUCO_ORIGINAL, DICT_4X4_50, "
                    "DICT_5X5_100, or an OpenCV dictionary .yml")
        ->capture_default_str();
    cmd->add_flag("--json", opt->json, "One JSON object per image per line");
    cmd->add_option("--debug-dir", opt->debug_dir, "Write one image per detector stage here");
    cmd->add_option("-K,--id-count", opt->id_count, "Id count K of the DAH id mapping")->capture_default_str();
    cmd->add_option("--max-hamming", opt->max_hamming, "Most ArUco bits corrected (default 4)");
    cmd->add_option("--calib", opt->calib, "Camera calibration JSON (fima calibrate): adds each pattern's pose");
    cmd->add_option("--intrinsics", opt->intrinsics, "fx,fy,cx,cy in pixels (no distortion): adds each pattern's pose");
    cmd->add_option("--size", opt->size, "Printed side of the DAH pattern, for pose")->capture_default_str();
    cmd->add_option("--docking", opt->docking, "Docking geometry JSON (docs/pose.md): adds the docking output");
    cmd->add_flag("--sequence", opt->sequence, "The images are consecutive frames: track poses across them");
    cmd->add_option("--registry", opt->registry,
                    "The plant's payloads (one a line, or the CSV of generate --csv): two ArUco ids of one pattern "
                    "read as the one registered payload they map to, where no Data Matrix decodes");
    cmd->add_flag("--no-dm-box-alone", opt->no_dm_box_alone,
                  "Do not read a boxed DAH Data Matrix without an ArUco (the paper's rule and ids+registry only)");
    cmd->callback([opt, &exit_code] { exit_code = runDetect(*opt); });
}

} // namespace fima::app
