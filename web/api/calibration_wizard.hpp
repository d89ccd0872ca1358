// The calibration wizard's state (docs/http-api.md "Calibration wizard", docs/calibration.md): a
// ChArUco board, the views taken of it (each detected when added), and the calibration computed
// from them, kept until a view changes. The web API's wizard endpoints are thin wrappers of it.
// Thread-safety: thread-safe (one mutex); compute() calibrates outside it, so that state() and
// the other endpoints answer while a computation runs.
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

class CalibrationWizard {
  public:
    explicit CalibrationWizard(std::size_t max_views = kMaxWizardViews) : max_views_(max_views) {}

    // {"board", "min_views", "views": [{"id", "source", "markers", "corners", "width", "height",
    // and after a computation "used", "rms_px", "problem"}], "result" (after a computation)}.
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

  private:
    struct View {
        int id = 0;
        std::string source; // "camera" or the uploaded file's name
        cv::Mat gray;
        int markers = 0;
        int corners = 0;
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
