// Camera intrinsics and lens distortion from views of a ChArUco board (OpenCV 4.6 contrib:
// cv::aruco::detectMarkers, interpolateCornersCharuco, calibrateCameraCharuco, which minimises
// reprojection error after Zhang's planar initialisation: Z. Zhang, "A flexible new technique for
// camera calibration", IEEE TPAMI 22(11), 2000). And the calibration file the pose code and the
// server read: JSON, format "fima-calibration/1" (docs/calibration.md).
// Thread-safety: pure functions; reentrant.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/calib/board.hpp"
#include "core/common/expected.hpp"
#include "core/sim/scene.hpp"

namespace fima::calib {

inline constexpr const char* kCalibrationFormat = "fima-calibration/1";

// One image of the board, with the name reports and errors give it (e.g. its file name).
struct CalibrationView {
    std::string name;
    cv::Mat image; // 8-bit grey or BGR
};

struct CalibrationOptions {
    int min_corners = 8;       // a view with fewer ChArUco corners is not used (4 is OpenCV's floor)
    int min_views = 5;         // usable views required; 15-25 give a good calibration
    int coverage_columns = 16; // coverage grid across the image; rows in proportion (2..64)
};

// What was found in one view, and what became of it.
struct ViewReport {
    std::string name;
    int markers = 0;     // board markers found
    int corners = 0;     // ChArUco corners found
    bool used = false;   // went into the calibration
    std::string problem; // why it was not used; empty when used
    double rms_px = 0;   // reprojection RMS of its corners (used views)
};

// Which parts of the image the used views' corners reached: a grid over the image.
struct Coverage {
    int columns = 0;
    int rows = 0;
    std::vector<int> corners_per_cell; // row-major, columns x rows
    double fraction = 0;               // share of cells holding at least one corner
    // One string per grid row: '#' a cell with corners, '.' one without.
    [[nodiscard]] std::vector<std::string> map() const;
};

// One-sigma uncertainties of the intrinsics, from calibrateCameraCharuco's extended overload.
struct IntrinsicsStdDev {
    double fx = 0;
    double fy = 0;
    double cx = 0;
    double cy = 0;
    std::vector<double> distortion; // same order and length as CameraCalibration::distortion
};

struct CameraCalibration {
    cv::Size image_size;                            // px
    cv::Matx33d camera_matrix = cv::Matx33d::eye(); // [fx 0 cx; 0 fy cy; 0 0 1], px
    std::vector<double> distortion;                 // OpenCV's order: k1, k2, p1, p2, k3 (4, 5, 8, 12 or 14)
    double rms_px = 0;                              // reprojection RMS over every used corner
    std::string board;                              // spec of the board the views show (may be empty)
    std::vector<ViewReport> views;                  // every view given, in order
    Coverage coverage;
    std::optional<IntrinsicsStdDev> std_dev;

    [[nodiscard]] double fx() const { return camera_matrix(0, 0); }
    [[nodiscard]] double fy() const { return camera_matrix(1, 1); }
    [[nodiscard]] double cx() const { return camera_matrix(0, 2); }
    [[nodiscard]] double cy() const { return camera_matrix(1, 2); }
};

// ChArUco corners found in one image: ids index the board's inner corners (row-major).
struct BoardDetection {
    int markers = 0;
    std::vector<cv::Point2f> corners;
    std::vector<int> ids;
};

// Finds the board's markers (sub-pixel corners, then refineDetectedMarkers with the board's
// layout), interpolates its chessboard corners from them and refines each corner to sub-pixel
// accuracy in a window that stays clear of the markers. `image`: 8-bit grey or BGR.
[[nodiscard]] BoardDetection detectBoard(const cv::Mat& image, const cv::Ptr<cv::aruco::CharucoBoard>& board);

// Calibrates from `views` of `board`. Every view is reported; views without the board, or with
// fewer than options.min_corners corners (or corners all on one line) are left out. Errors: no
// views, an empty image, images of different sizes, the board found in none of them, fewer than
// options.min_views usable views (each rejected view and why), a bad board spec or option, or
// OpenCV failing to converge.
[[nodiscard]] Expected<CameraCalibration> calibrate(const std::vector<CalibrationView>& views, const BoardSpec& board,
                                                    const CalibrationOptions& options = {});

// The calibration file ("format": "fima-calibration/1"; every field in docs/calibration.md).
[[nodiscard]] nlohmann::json calibrationJson(const CameraCalibration& calibration);

// Reads a calibration file's JSON, validating every field. Errors: not a JSON object, another
// format or version, a field missing, of the wrong type or size, not finite, or out of range
// (focal lengths must be positive, the principal point inside the image, no skew).
[[nodiscard]] Expected<CameraCalibration> calibrationFromJson(const nlohmann::json& json);
// The file's text: JSON within core/common/bounded_json.hpp's limits (nested at most 64 deep,
// 16 MiB), then calibrationFromJson.
[[nodiscard]] Expected<CameraCalibration> parseCalibration(std::string_view text);

// The exact calibration of a simulated camera (core/sim): its model's intrinsics and distortion,
// no views. What `fima simulate` writes beside its frames and the service records with replays.
[[nodiscard]] CameraCalibration calibrationOfModel(const sim::CameraModel& camera);

} // namespace fima::calib
