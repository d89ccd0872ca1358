#include "app/cmd_calibrate.hpp"

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>

#include "app/cli_support.hpp"
#include "core/calib/calibration.hpp"

namespace fima::app {
namespace {

struct CalibrateOptions {
    std::string board;
    std::vector<std::string> images;
    std::string out;
    bool json = false;
    int min_views = calib::CalibrationOptions{}.min_views;
    int min_corners = calib::CalibrationOptions{}.min_corners;
};

// Below these the report suggests more or better views.
constexpr double kHighRmsPx = 1.0;
constexpr double kLowCoverage = 0.6;

void printReport(const calib::CameraCalibration& c) {
    int used = 0;
    for (const auto& v : c.views)
        used += v.used ? 1 : 0;
    std::printf("calibration from %d of %zu views of %s, %dx%d px\n", used, c.views.size(), c.board.c_str(),
                c.image_size.width, c.image_size.height);
    std::printf("  RMS reprojection error %.3f px\n", c.rms_px);
    // "900.12 px" or, with OpenCV's uncertainty, "900.12 +- 0.35 px".
    const auto px = [&](double value, double sigma) {
        char buf[64];
        if (c.std_dev) {
            std::snprintf(buf, sizeof buf, "%.2f +- %.2f px", value, sigma);
        } else {
            std::snprintf(buf, sizeof buf, "%.2f px", value);
        }
        return std::string(buf);
    };
    const calib::IntrinsicsStdDev sd = c.std_dev.value_or(calib::IntrinsicsStdDev{});
    std::printf("  fx %s, fy %s\n", px(c.fx(), sd.fx).c_str(), px(c.fy(), sd.fy).c_str());
    std::printf("  cx %s, cy %s\n", px(c.cx(), sd.cx).c_str(), px(c.cy(), sd.cy).c_str());
    static constexpr const char* kNames[] = {"k1", "k2", "p1", "p2", "k3"};
    std::printf("  distortion");
    for (std::size_t i = 0; i < c.distortion.size(); ++i) {
        if (i < 5) {
            std::printf(" %s %.5f", kNames[i], c.distortion[i]);
        } else {
            std::printf(" %.5f", c.distortion[i]);
        }
    }
    std::printf("\nviews:\n");
    int width = 0;
    for (const auto& v : c.views)
        width = std::max(width, static_cast<int>(v.name.size()));
    for (const auto& v : c.views) {
        if (v.used) {
            std::printf("  %-*s %3d corners  rms %.3f px\n", width, v.name.c_str(), v.corners, v.rms_px);
        } else {
            std::printf("  %-*s not used: %s\n", width, v.name.c_str(), v.problem.c_str());
        }
    }
    std::printf("coverage: corners reach %.0f%% of the image (%dx%d grid, '#' a cell with corners)\n",
                100 * c.coverage.fraction, c.coverage.columns, c.coverage.rows);
    for (const auto& line : c.coverage.map())
        std::printf("  %s\n", line.c_str());
    if (c.rms_px > kHighRmsPx) {
        std::printf("warning: the RMS error is over %.1f px: check focus, motion blur and that the board is flat\n",
                    kHighRmsPx);
    }
    if (c.coverage.fraction < kLowCoverage) {
        std::printf("warning: the corners reach only %.0f%% of the image: add views with the board near its edges "
                    "and corners (docs/calibration.md)\n",
                    100 * c.coverage.fraction);
    }
}

int runCalibrate(const CalibrateOptions& opt) {
    auto spec = calib::parseBoardSpec(opt.board);
    if (!spec) {
        printError(spec.error().message);
        return kExitUsage;
    }
    calib::CalibrationOptions options;
    options.min_views = opt.min_views;
    options.min_corners = opt.min_corners;
    if (options.min_views < 1) {
        printError("--min-views must be at least 1");
        return kExitUsage;
    }
    if (options.min_corners < 4) {
        printError("--min-corners must be at least 4");
        return kExitUsage;
    }
    std::vector<calib::CalibrationView> views;
    for (const auto& file : opt.images) {
        auto image = readGrayImage(file);
        if (!image) {
            printError(image.error().message);
            return kExitFailure;
        }
        views.push_back({file, std::move(*image)});
    }
    auto result = calib::calibrate(views, *spec, options);
    if (!result) {
        printError(result.error().message);
        return kExitFailure;
    }
    const std::string text = calib::calibrationJson(*result).dump(2) + "\n";
    if (!opt.out.empty()) {
        if (auto st = writeFileAtomic(opt.out, text); !st) {
            printError(st.error().message);
            return kExitUsage;
        }
    }
    if (opt.json) {
        std::cout << text;
    } else {
        printReport(*result);
        if (!opt.out.empty()) std::printf("wrote %s\n", opt.out.c_str());
    }
    return kExitOk;
}

} // namespace

void addCalibrateCommand(CLI::App& app, int& exit_code) {
    auto opt = std::make_shared<CalibrateOptions>();
    auto* cmd = app.add_subcommand("calibrate", "Camera intrinsics and lens distortion from ChArUco board images");
    cmd->footer("Example:\n"
                "  fima generate --charuco --out board.pdf\n"
                "  fima calibrate --board " +
                calib::formatBoardSpec(calib::BoardSpec{}) +
                " -o calib.json view*.png\n"
                "Take 15-25 views: board tilted 20-45 degrees in different directions, near every edge and corner "
                "(docs/calibration.md).\n"
                "Exit codes: 0 calibrated; 1 the images do not allow a calibration (unreadable, different sizes, no "
                "board, too few good views); 2 bad options (nothing is written).");
    cmd->add_option("--board", opt->board, "Board spec, as printed in the board's caption (charuco:COLSxROWS,...)")
        ->required();
    cmd->add_option("images", opt->images, "Images of the board (PNG, JPEG, PGM, ...), all from one camera")
        ->required();
    cmd->add_option("-o,--out", opt->out, "Write the calibration file (JSON, fima-calibration/1) here");
    cmd->add_flag("--json", opt->json, "Print the calibration as JSON instead of the report");
    cmd->add_option("--min-views", opt->min_views, "Usable views required")->capture_default_str();
    cmd->add_option("--min-corners", opt->min_corners, "Corners a view needs to be used")->capture_default_str();
    cmd->callback([opt, &exit_code] { exit_code = runCalibrate(*opt); });
}

} // namespace fima::app
