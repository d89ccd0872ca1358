#include "web/api/calibration_wizard.hpp"

#include <algorithm>
#include <utility>

namespace fima::web {

using nlohmann::json;

json CalibrationWizard::stateLocked() const {
    json views = json::array();
    for (std::size_t i = 0; i < views_.size(); ++i) {
        const View& v = views_[i];
        json j{{"id", v.id},           {"source", v.source},   {"markers", v.markers},
               {"corners", v.corners}, {"width", v.gray.cols}, {"height", v.gray.rows}};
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
                       {"coverage", {{"fraction", r.coverage.fraction}, {"map", r.coverage.map()}}}};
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
    const std::lock_guard lock(mutex_);
    // Checked again: the board or the views may have changed while the view was detected.
    if (calib::formatBoardSpec(board_) != calib::formatBoardSpec(board))
        return invalidArgument("the wizard started over with another board meanwhile: add the view again");
    if (views_.size() >= max_views_)
        return invalidArgument("the wizard holds " + std::to_string(max_views_) + " views at most: delete some");
    if (!views_.empty() && views_.front().gray.size() != gray.size())
        return invalidArgument("every view must have the size of the first");
    views_.push_back(
        {next_id_++, std::move(source), std::move(gray), found.markers, static_cast<int>(found.corners.size())});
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

std::optional<json> CalibrationWizard::resultFile() const {
    const std::lock_guard lock(mutex_);
    if (!result_) return std::nullopt;
    return calib::calibrationJson(*result_);
}

} // namespace fima::web
