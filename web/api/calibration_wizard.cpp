#include "web/api/calibration_wizard.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace fima::web {

using nlohmann::json;

namespace {

std::string fixedText(double value, int digits) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", digits, value);
    return buf;
}

// "a", "a and b", "a, b and c".
std::string joinWithAnd(const std::vector<std::string>& parts) {
    std::string out;
    for (std::size_t i = 0; i < parts.size(); ++i) {
        if (i > 0) out += i + 1 == parts.size() ? " and " : ", ";
        out += parts[i];
    }
    return out;
}

// The regions as a phrase: all four corners (or edges) read as "the corners" ("the edges").
std::string regionsPhrase(const std::vector<std::string>& regions) {
    const auto has = [&](const std::string& r) {
        return std::find(regions.begin(), regions.end(), r) != regions.end();
    };
    const bool corners = has("the top-left corner") && has("the top-right corner") && has("the bottom-left corner") &&
                         has("the bottom-right corner");
    const bool edges = has("the top edge") && has("the left edge") && has("the right edge") && has("the bottom edge");
    std::vector<std::string> parts;
    if (corners) parts.emplace_back("the corners");
    if (edges) parts.emplace_back("the edges");
    for (const auto& r : regions) {
        const bool corner = r.ends_with(" corner"), edge = r.ends_with(" edge");
        if ((corner && corners) || (edge && edges)) continue;
        parts.push_back(r);
    }
    return joinWithAnd(parts);
}

// Up to `most` of `corners`, evenly picked, as [x, y] rounded to 0.1 px.
json cornerPoints(const std::vector<cv::Point2f>& corners, std::size_t most) {
    json out = json::array();
    const std::size_t step = corners.size() <= most ? 1 : (corners.size() + most - 1) / most;
    for (std::size_t i = 0; i < corners.size(); i += step)
        out.push_back({std::round(corners[i].x * 10) / 10, std::round(corners[i].y * 10) / 10});
    return out;
}

json coverageJson(const calib::Coverage& c) {
    json cells = json::array();
    for (int r = 0; r < c.rows; ++r) {
        const auto begin = c.corners_per_cell.begin() + static_cast<std::ptrdiff_t>(r) * c.columns;
        cells.push_back(std::vector<int>(begin, begin + c.columns));
    }
    return {{"fraction", c.fraction},
            {"columns", c.columns},
            {"rows", c.rows},
            {"corners_per_cell", cells},
            {"map", c.map()}};
}

} // namespace

std::string thumbnailJpeg(const cv::Mat& gray, const std::vector<cv::Point2f>& corners, int max_side) {
    if (gray.empty() || max_side < 1) return {};
    const double scale = std::min(1.0, static_cast<double>(max_side) / std::max(gray.cols, gray.rows));
    cv::Mat small;
    if (scale < 1.0) {
        const cv::Size size(std::max(1, static_cast<int>(std::lround(gray.cols * scale))),
                            std::max(1, static_cast<int>(std::lround(gray.rows * scale))));
        cv::resize(gray, small, size, 0, 0, cv::INTER_AREA);
    } else {
        small = gray;
    }
    cv::Mat colour;
    if (small.channels() == 1) {
        cv::cvtColor(small, colour, cv::COLOR_GRAY2BGR);
    } else {
        colour = small.clone();
    }
    // Sub-pixel centres (4 fractional bits): the dots sit where the corners are, not a pixel off.
    constexpr int kShift = 4;
    const double sx = static_cast<double>(colour.cols) / gray.cols, sy = static_cast<double>(colour.rows) / gray.rows;
    const int radius = std::max(2, std::min(colour.cols, colour.rows) / 80);
    for (const auto& p : corners) {
        const cv::Point centre(static_cast<int>(std::lround(((p.x + 0.5) * sx - 0.5) * (1 << kShift))),
                               static_cast<int>(std::lround(((p.y + 0.5) * sy - 0.5) * (1 << kShift))));
        cv::circle(colour, centre, radius << kShift, cv::Scalar(0, 220, 0), cv::FILLED, cv::LINE_AA, kShift);
    }
    std::vector<unsigned char> jpeg;
    cv::imencode(".jpg", colour, jpeg, {cv::IMWRITE_JPEG_QUALITY, 80});
    return {jpeg.begin(), jpeg.end()};
}

std::vector<std::string> sparseRegions(const calib::Coverage& coverage) {
    const int columns = coverage.columns, rows = coverage.rows;
    if (columns < 1 || rows < 1 || coverage.corners_per_cell.size() != static_cast<std::size_t>(columns * rows))
        return {};
    static const char* const kNames[9] = {"the top-left corner",    "the top edge",    "the top-right corner",
                                          "the left edge",          "the centre",      "the right edge",
                                          "the bottom-left corner", "the bottom edge", "the bottom-right corner"};
    int cells[9] = {};
    int reached[9] = {};
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < columns; ++c) {
            // Each cell's region by its centre: a 16x9 grid splits 5/6/5 across and 3/3/3 down.
            const int rr = std::min(2, static_cast<int>((r + 0.5) * 3 / rows));
            const int rc = std::min(2, static_cast<int>((c + 0.5) * 3 / columns));
            ++cells[rr * 3 + rc];
            if (coverage.corners_per_cell[static_cast<std::size_t>(r * columns + c)] > 0) ++reached[rr * 3 + rc];
        }
    }
    std::vector<std::string> out;
    for (int i = 0; i < 9; ++i)
        if (cells[i] > 0 && 2 * reached[i] < cells[i]) out.emplace_back(kNames[i]);
    return out;
}

const char* verdictGradeName(VerdictGrade grade) {
    switch (grade) {
    case VerdictGrade::Good:
        return "good";
    case VerdictGrade::Usable:
        return "usable";
    case VerdictGrade::NotGoodEnough:
        break;
    }
    return "not good enough";
}

CalibrationVerdict calibrationVerdict(const calib::CameraCalibration& result, const VerdictThresholds& limits) {
    CalibrationVerdict v;
    const int used =
        static_cast<int>(std::count_if(result.views.begin(), result.views.end(), [](const auto& r) { return r.used; }));
    const double coverage = result.coverage.fraction;
    // The focal length's relative uncertainty: where the views all face the camera, fx and fy
    // cannot be told from the distance, and it grows (what "add tilted views" answers).
    std::optional<double> focal_sd;
    if (result.std_dev && result.fx() > 0 && result.fy() > 0)
        focal_sd = std::max(result.std_dev->fx / result.fx(), result.std_dev->fy / result.fy());
    const auto meets = [&](double rms, double cover, int views, double focal) {
        return result.rms_px <= rms && coverage >= cover && used >= views && (!focal_sd || *focal_sd <= focal);
    };
    v.grade = meets(limits.good_rms_px, limits.good_coverage, limits.good_views, limits.good_focal_sd)
                  ? VerdictGrade::Good
              : meets(limits.usable_rms_px, limits.usable_coverage, limits.usable_views, limits.usable_focal_sd)
                  ? VerdictGrade::Usable
                  : VerdictGrade::NotGoodEnough;

    v.sparse_regions = sparseRegions(result.coverage);
    if (!v.sparse_regions.empty()) {
        v.advice.push_back("add views in " + regionsPhrase(v.sparse_regions));
    } else if (coverage < limits.good_coverage) {
        v.advice.emplace_back("add views reaching more of the image");
    }
    if (focal_sd && *focal_sd > limits.good_focal_sd)
        v.advice.emplace_back("add tilted views (20-45 degrees, in different directions)");
    if (used < limits.good_views)
        v.advice.push_back("add views (" + std::to_string(used) + " used; " + std::to_string(limits.good_views) +
                           " or more pin down the lens distortion)");
    if (!(result.rms_px <= limits.good_rms_px)) {
        const calib::ViewReport* worst = nullptr;
        for (const auto& r : result.views)
            if (r.used && (worst == nullptr || r.rms_px > worst->rms_px)) worst = &r;
        std::string what = "check that the board is flat and its spec is right";
        if (worst != nullptr)
            what = "delete or retake " + worst->name + " (the highest error, " + fixedText(worst->rms_px, 2) +
                   " px) and " + what;
        v.advice.push_back(std::move(what));
    }

    v.text = std::string(verdictGradeName(v.grade)) + ": RMS " + fixedText(result.rms_px, 2) + " px, coverage " +
             std::to_string(static_cast<int>(std::lround(100 * std::clamp(coverage, 0.0, 1.0)))) + "%";
    for (const auto& a : v.advice)
        v.text += "; " + a;
    return v;
}

json CalibrationWizard::stateLocked() const {
    json views = json::array();
    for (std::size_t i = 0; i < views_.size(); ++i) {
        const View& v = views_[i];
        json j{{"id", v.id},
               {"source", v.source},
               {"markers", v.markers},
               {"corners", v.corners.size()},
               {"width", v.gray.cols},
               {"height", v.gray.rows},
               {"points", cornerPoints(v.corners, kMaxStateCornersPerView)}};
        if (result_ && i < result_->views.size()) {
            const auto& report = result_->views[i];
            j["used"] = report.used;
            j["rms_px"] = report.rms_px;
            if (!report.problem.empty()) j["problem"] = report.problem;
        }
        views.push_back(std::move(j));
    }
    json j{{"board", calib::formatBoardSpec(board_)}, {"views", views}, {"min_views", kMinWizardViews}};
    if (result_) {
        const auto& r = *result_;
        j["result"] = {{"rms_px", r.rms_px},
                       {"fx", r.fx()},
                       {"fy", r.fy()},
                       {"cx", r.cx()},
                       {"cy", r.cy()},
                       {"distortion", r.distortion},
                       {"image_size", {{"width", r.image_size.width}, {"height", r.image_size.height}}},
                       {"coverage", coverageJson(r.coverage)}};
        const CalibrationVerdict verdict = calibrationVerdict(r);
        j["result"]["views_used"] =
            std::count_if(r.views.begin(), r.views.end(), [](const auto& report) { return report.used; });
        j["result"]["verdict"] = {{"grade", verdictGradeName(verdict.grade)},
                                  {"text", verdict.text},
                                  {"advice", verdict.advice},
                                  {"sparse_regions", verdict.sparse_regions}};
    }
    return j;
}

json CalibrationWizard::state() const {
    const std::lock_guard lock(mutex_);
    return stateLocked();
}

void CalibrationWizard::start(calib::BoardSpec board) {
    const std::lock_guard lock(mutex_);
    board_ = std::move(board);
    views_.clear();
    result_.reset();
    ++generation_;
}

Expected<int> CalibrationWizard::addView(cv::Mat gray, std::string source) {
    calib::BoardSpec board;
    {
        const std::lock_guard lock(mutex_);
        if (views_.size() >= max_views_)
            return invalidArgument("the wizard holds " + std::to_string(max_views_) + " views at most: delete some");
        if (!views_.empty() && views_.front().gray.size() != gray.size())
            return invalidArgument("every view must have the size of the first (" +
                                   std::to_string(views_.front().gray.cols) + "x" +
                                   std::to_string(views_.front().gray.rows) + ")");
        board = board_;
    }
    auto charuco = calib::makeCharucoBoard(board);
    if (!charuco) return charuco.error();
    const calib::BoardDetection found = calib::detectBoard(gray, *charuco);
    // A view the calibration would leave out (no board in view, or too little of it) is refused
    // here, where the user can still aim the camera or pick another image.
    const int min_corners = calib::CalibrationOptions{}.min_corners;
    if (static_cast<int>(found.corners.size()) < min_corners) {
        return invalidArgument(found.corners.empty()
                                   ? "the board is not in view (no ChArUco corner found): the view is not added"
                                   : "only " + std::to_string(found.corners.size()) +
                                         " ChArUco corners found, a view needs " + std::to_string(min_corners) +
                                         ": the view is not added (show more of the board)");
    }
    std::string thumbnail = thumbnailJpeg(gray, found.corners);
    const std::lock_guard lock(mutex_);
    // Checked again: the board or the views may have changed while the view was detected.
    if (calib::formatBoardSpec(board_) != calib::formatBoardSpec(board))
        return invalidArgument("the wizard started over with another board meanwhile: add the view again");
    if (views_.size() >= max_views_)
        return invalidArgument("the wizard holds " + std::to_string(max_views_) + " views at most: delete some");
    if (!views_.empty() && views_.front().gray.size() != gray.size())
        return invalidArgument("every view must have the size of the first");
    views_.push_back(
        {next_id_++, std::move(source), std::move(gray), found.markers, found.corners, std::move(thumbnail)});
    result_.reset();
    ++generation_;
    return views_.back().id;
}

bool CalibrationWizard::deleteView(int id) {
    const std::lock_guard lock(mutex_);
    const auto it = std::find_if(views_.begin(), views_.end(), [&](const View& v) { return v.id == id; });
    if (it == views_.end()) return false;
    views_.erase(it);
    result_.reset();
    ++generation_;
    return true;
}

Expected<bool> CalibrationWizard::compute() {
    std::vector<calib::CalibrationView> views;
    calib::BoardSpec board;
    int generation = 0;
    {
        const std::lock_guard lock(mutex_);
        for (const auto& v : views_)
            views.push_back({"view " + std::to_string(v.id), v.gray});
        board = board_;
        generation = generation_;
    }
    // Outside the lock: this takes a second or more; the images are shared read-only.
    auto result = calib::calibrate(views, board);
    if (!result) return invalidArgument(result.error().message);
    const std::lock_guard lock(mutex_);
    if (generation_ != generation) return false;
    result_ = std::move(*result);
    return true;
}

std::optional<std::string> CalibrationWizard::thumbnail(int id) const {
    const std::lock_guard lock(mutex_);
    const auto it = std::find_if(views_.begin(), views_.end(), [&](const View& v) { return v.id == id; });
    if (it == views_.end()) return std::nullopt;
    return it->thumbnail;
}

std::optional<json> CalibrationWizard::resultFile() const {
    const std::lock_guard lock(mutex_);
    if (!result_) return std::nullopt;
    return calib::calibrationJson(*result_);
}

} // namespace fima::web
