// The calibration wizard's state (docs/http-api.md "Calibration wizard", docs/calibration.md): a
// ChArUco board, the views taken of it (each detected when added, with a thumbnail showing its
// corners), the calibration computed from them, kept until a view changes, and the verdict on it.
// The web API's wizard endpoints are thin wrappers of it.
// Thread-safety: thread-safe (one mutex); compute() calibrates outside it, so that state() and
// the other endpoints answer while a computation runs. The free functions are pure.
#pragma once

#include <cstddef>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/calib/board.hpp"
#include "core/calib/calibration.hpp"
#include "core/common/expected.hpp"

namespace fima::web {

inline constexpr std::size_t kMaxWizardViews = 60;
inline constexpr int kMinWizardViews = 5; // what the page asks for (calib::calibrate needs fewer)
// A thumbnail fits in this square (px): 60 of them are under 2 MB beside the views' own images.
inline constexpr int kThumbnailMaxSide = 240;
// The state lists at most this many of a view's corners (evenly picked) for the page's coverage
// map: a dot map needs no more, and a 40x40 board's 1521 corners in 60 views would make every
// state answer a megabyte.
inline constexpr std::size_t kMaxStateCornersPerView = 200;

// `gray` scaled to fit kThumbnailMaxSide (`max_side`) square, never enlarged, with `corners`
// (px in `gray`) drawn as green dots: JPEG bytes. Empty for an empty image.
[[nodiscard]] std::string thumbnailJpeg(const cv::Mat& gray, const std::vector<cv::Point2f>& corners,
                                        int max_side = kThumbnailMaxSide);

// The image's nine regions (3x3: corners, edges, centre) in which under half the coverage grid's
// cells hold a corner, as "the top-left corner", "the top edge", ..., "the centre", in reading
// order. Empty for an empty grid.
[[nodiscard]] std::vector<std::string> sparseRegions(const calib::Coverage& coverage);

// The verdict on a calibration, for a plant engineer (docs/calibration.md "The verdict"): the
// grade, and a sentence ("good: RMS 0.07 px, coverage 61%" then what would improve it, each
// after "; ").
enum class VerdictGrade { Good, Usable, NotGoodEnough };
struct CalibrationVerdict {
    VerdictGrade grade = VerdictGrade::NotGoodEnough;
    std::string text;                        // the sentence
    std::vector<std::string> advice;         // what the sentence says to do, each alone
    std::vector<std::string> sparse_regions; // sparseRegions(coverage)
};
// The thresholds (docs/calibration.md says why each): good needs every "good" one, usable every
// "usable" one.
struct VerdictThresholds {
    double good_rms_px = 0.3, usable_rms_px = 1.0;
    double good_coverage = 0.6, usable_coverage = 0.4;
    int good_views = 10, usable_views = kMinWizardViews;
    // One standard deviation of fx and fy over their value: the share of every distance the pose
    // reports that the focal length's uncertainty may take.
    double good_focal_sd = 0.005, usable_focal_sd = 0.02;
};
[[nodiscard]] const char* verdictGradeName(VerdictGrade grade); // "good", "usable", "not good enough"
[[nodiscard]] CalibrationVerdict calibrationVerdict(const calib::CameraCalibration& result,
                                                    const VerdictThresholds& limits = {});

class CalibrationWizard {
  public:
    explicit CalibrationWizard(std::size_t max_views = kMaxWizardViews) : max_views_(max_views) {}

    // {"board", "min_views", "views": [{"id", "source", "markers", "corners", "width", "height",
    // "points" (up to kMaxStateCornersPerView of its corners, [x, y] px), and after a computation
    // "used", "rms_px", "problem"}], "result" (after a computation; with "verdict" and the
    // coverage grid)}. Views in capture order (their ids ascend).
    [[nodiscard]] nlohmann::json state() const;

    // Starts over with `board`: no views, no result.
    void start(calib::BoardSpec board);

    // Adds a view (detected now: markers and corners) and forgets the result; its id. Errors
    // (InvalidArgument): the wizard is full, or the view's size differs from the first view's.
    [[nodiscard]] Expected<int> addView(cv::Mat gray, std::string source);

    // Removes view `id` and forgets the result; false when there is no such view.
    bool deleteView(int id);

    // Calibrates from the views (seconds: outside the lock). true: the result is kept; false: the
    // views changed meanwhile, nothing is kept. Errors (InvalidArgument): what calib::calibrate
    // says (too few views, too few corners, ...).
    [[nodiscard]] Expected<bool> compute();

    // The computed calibration as a fima-calibration/1 file, or none before a computation.
    [[nodiscard]] std::optional<nlohmann::json> resultFile() const;

    // View `id`'s thumbnail (thumbnailJpeg, made when it was added), or none: no such view.
    [[nodiscard]] std::optional<std::string> thumbnail(int id) const;

  private:
    struct View {
        int id = 0;
        std::string source; // "camera" or the uploaded file's name
        cv::Mat gray;
        int markers = 0;
        std::vector<cv::Point2f> corners; // ChArUco corners found, px
        std::string thumbnail;            // JPEG
    };
    [[nodiscard]] nlohmann::json stateLocked() const;

    const std::size_t max_views_;
    mutable std::mutex mutex_; // guards everything below
    calib::BoardSpec board_;
    std::vector<View> views_;
    int next_id_ = 1;
    int generation_ = 0; // bumped by every change of the views: compute() knows its views are current
    std::optional<calib::CameraCalibration> result_;
};

} // namespace fima::web
