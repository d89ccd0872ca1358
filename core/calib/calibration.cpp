#include "core/calib/calibration.hpp"

#include <algorithm>
#include <cmath>
#include <set>

#include <opencv2/aruco.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/common/bounded_json.hpp"

namespace fima::calib {
namespace {

using nlohmann::json;

std::string sizeText(cv::Size s) { return std::to_string(s.width) + "x" + std::to_string(s.height); }

cv::Mat toGray(const cv::Mat& image) {
    if (image.channels() == 1) return image;
    cv::Mat gray;
    cv::cvtColor(image, gray, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
    return gray;
}

// Corners all on one row or one column of the board fix no homography: calibration needs two of each.
bool spansTwoLines(const std::vector<int>& ids, int corners_across) {
    std::set<int> rows, cols;
    for (int id : ids) {
        rows.insert(id / corners_across);
        cols.insert(id % corners_across);
    }
    return rows.size() >= 2 && cols.size() >= 2;
}

Coverage coverageOf(const std::vector<std::vector<cv::Point2f>>& corners, cv::Size image, int columns) {
    Coverage c;
    c.columns = columns;
    c.rows = std::max(1, static_cast<int>(std::lround(static_cast<double>(columns) * image.height / image.width)));
    c.corners_per_cell.assign(static_cast<std::size_t>(c.columns * c.rows), 0);
    for (const auto& view : corners) {
        for (const auto& p : view) {
            const int col = std::clamp(static_cast<int>((p.x + 0.5) * c.columns / image.width), 0, c.columns - 1);
            const int row = std::clamp(static_cast<int>((p.y + 0.5) * c.rows / image.height), 0, c.rows - 1);
            ++c.corners_per_cell[static_cast<std::size_t>(row * c.columns + col)];
        }
    }
    const auto touched =
        std::count_if(c.corners_per_cell.begin(), c.corners_per_cell.end(), [](int n) { return n > 0; });
    c.fraction = static_cast<double>(touched) / static_cast<double>(c.corners_per_cell.size());
    return c;
}

// --- reading JSON with a clear message for each way a field can be wrong ---

struct Reader {
    std::string error;

    bool fail(const std::string& message) {
        if (error.empty()) error = message;
        return false;
    }
    const json* field(const json& object, const char* name, const std::string& where, bool required = true) {
        const auto it = object.find(name);
        if (it == object.end()) {
            if (required) fail("missing field '" + where + name + "'");
            return nullptr;
        }
        return &*it;
    }
    bool number(const json& v, const std::string& name, double& out) {
        if (!v.is_number()) return fail("'" + name + "' must be a number");
        out = v.get<double>();
        if (!std::isfinite(out)) return fail("'" + name + "' must be finite");
        return true;
    }
    bool nonNegative(const json& v, const std::string& name, double& out) {
        if (!number(v, name, out)) return false;
        return out >= 0 || fail("'" + name + "' must not be negative");
    }
    bool integer(const json& v, const std::string& name, int lo, int hi, int& out) {
        if (!v.is_number_integer()) return fail("'" + name + "' must be an integer");
        const auto value = v.get<long long>();
        if (value < lo || value > hi) {
            return fail("'" + name + "' must be from " + std::to_string(lo) + " to " + std::to_string(hi));
        }
        out = static_cast<int>(value);
        return true;
    }
    bool numbers(const json& v, const std::string& name, std::vector<double>& out) {
        if (!v.is_array()) return fail("'" + name + "' must be an array of numbers");
        out.clear();
        for (std::size_t i = 0; i < v.size(); ++i) {
            double x = 0;
            if (!number(v[i], name + "[" + std::to_string(i) + "]", x)) return false;
            out.push_back(x);
        }
        return true;
    }
};

bool validDistortionSize(std::size_t n) { return n == 4 || n == 5 || n == 8 || n == 12 || n == 14; }

} // namespace

std::vector<std::string> Coverage::map() const {
    std::vector<std::string> lines;
    for (int r = 0; r < rows; ++r) {
        std::string line;
        for (int c = 0; c < columns; ++c)
            line += corners_per_cell[static_cast<std::size_t>(r * columns + c)] > 0 ? '#' : '.';
        lines.push_back(line);
    }
    return lines;
}

BoardDetection detectBoard(const cv::Mat& image, const cv::Ptr<cv::aruco::CharucoBoard>& board) {
    BoardDetection found;
    const cv::Mat gray = toGray(image);
    auto params = cv::aruco::DetectorParameters::create();
    params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_NONE;
    std::vector<std::vector<cv::Point2f>> markers, rejected;
    std::vector<int> ids;
    cv::aruco::detectMarkers(gray, board->dictionary, markers, ids, params, rejected);
    // A board's layout predicts where its missing markers are: look for them there.
    if (!ids.empty()) cv::aruco::refineDetectedMarkers(gray, board, markers, ids, rejected);
    // Only this board's markers count (a marker of the same dictionary elsewhere in view does not).
    std::vector<std::vector<cv::Point2f>> own;
    std::vector<int> own_ids;
    for (std::size_t i = 0; i < ids.size(); ++i) {
        if (ids[i] >= 0 && ids[i] < static_cast<int>(board->ids.size())) {
            own.push_back(markers[i]);
            own_ids.push_back(ids[i]);
        }
    }
    found.markers = static_cast<int>(own_ids.size());
    if (own_ids.empty()) return found;
    // Each marker's homography predicts the chessboard corners next to it (OpenCV's local
    // interpolation). OpenCV 4.6's interpolateCornersCharuco then refines them with its window
    // size passed as cornerSubPix's zero zone and a 0.1 px stop: measured on synthetic views, its
    // corners are 0.7 px RMS off on clean views and up to 7 px off on tilted ones. So the
    // prediction is done here and refined here.
    std::vector<int> index_of(board->ids.size(), -1); // board marker -> index in `own`
    std::vector<cv::Matx33d> homographies(own.size());
    for (std::size_t i = 0; i < own.size(); ++i) {
        const auto& obj = board->objPoints[static_cast<std::size_t>(own_ids[i])];
        const std::vector<cv::Point2f> plane{
            {obj[0].x, obj[0].y}, {obj[1].x, obj[1].y}, {obj[2].x, obj[2].y}, {obj[3].x, obj[3].y}};
        homographies[i] = cv::Matx33d(cv::getPerspectiveTransform(plane, own[i]));
        index_of[static_cast<std::size_t>(own_ids[i])] = static_cast<int>(i);
    }
    const cv::TermCriteria criteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 50, 0.001);
    for (std::size_t id = 0; id < board->chessboardCorners.size(); ++id) {
        const cv::Point3f& c = board->chessboardCorners[id];
        // Every marker beside the corner must be seen (OpenCV's minMarkers = 2 for inner corners).
        cv::Point2d predicted(0, 0);
        double nearest = 1e9;
        bool all_seen = !board->nearestMarkerIdx[id].empty();
        for (int m : board->nearestMarkerIdx[id]) {
            const int k = index_of[static_cast<std::size_t>(m)];
            if (k < 0) {
                all_seen = false;
                break;
            }
            const cv::Vec3d p = homographies[static_cast<std::size_t>(k)] * cv::Vec3d(c.x, c.y, 1);
            predicted += cv::Point2d(p[0] / p[2], p[1] / p[2]);
        }
        if (!all_seen) continue;
        predicted /= static_cast<double>(board->nearestMarkerIdx[id].size());
        for (int m : board->nearestMarkerIdx[id]) {
            for (const auto& q : own[static_cast<std::size_t>(index_of[static_cast<std::size_t>(m)])])
                nearest = std::min(nearest, cv::norm(cv::Point2d(q) - predicted));
        }
        // The window ends short of the nearest marker corner, whichever way the board turns (the
        // marker's black would pull the corner), with room for blur.
        const int half = std::clamp(static_cast<int>(nearest / std::sqrt(2.0) - 1.5), 2, 12);
        if (predicted.x < half + 1 || predicted.y < half + 1 || predicted.x > gray.cols - half - 2 ||
            predicted.y > gray.rows - half - 2) {
            continue;
        }
        std::vector<cv::Point2f> refined{cv::Point2f(predicted)};
        cv::cornerSubPix(gray, refined, {half, half}, {-1, -1}, criteria);
        // A corner that runs off is not one this window can see: leave it out.
        if (cv::norm(cv::Point2d(refined[0]) - predicted) > half / 2.0) continue;
        found.corners.push_back(refined[0]);
        found.ids.push_back(static_cast<int>(id));
    }
    return found;
}

Expected<CameraCalibration> calibrate(const std::vector<CalibrationView>& views, const BoardSpec& spec,
                                      const CalibrationOptions& options) {
    auto made = makeCharucoBoard(spec);
    if (!made) return made.error();
    const cv::Ptr<cv::aruco::CharucoBoard>& board = *made;
    if (options.min_corners < 4) return invalidArgument("a view needs at least 4 corners (min_corners)");
    if (options.min_views < 1) return invalidArgument("at least one view is needed (min_views)");
    if (options.coverage_columns < 2 || options.coverage_columns > 64) {
        return invalidArgument("the coverage grid must have 2 to 64 columns");
    }
    if (views.empty()) return invalidArgument("no views to calibrate from");
    for (const auto& v : views) {
        if (v.image.empty()) return invalidArgument(v.name + ": empty image");
        if (v.image.depth() != CV_8U ||
            (v.image.channels() != 1 && v.image.channels() != 3 && v.image.channels() != 4)) {
            return invalidArgument(v.name + ": not an 8-bit grey or colour image");
        }
        if (v.image.size() != views.front().image.size()) {
            return invalidArgument(v.name + " is " + sizeText(v.image.size()) + " but " + views.front().name + " is " +
                                   sizeText(views.front().image.size()) +
                                   ": every view must come from the same camera at the same resolution");
        }
    }
    CameraCalibration result;
    result.image_size = views.front().image.size();
    result.board = formatBoardSpec(spec);
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<std::vector<int>> corner_ids;
    std::vector<std::size_t> used; // index into views of each calibration view
    int with_markers = 0;
    for (std::size_t i = 0; i < views.size(); ++i) {
        ViewReport report;
        report.name = views[i].name;
        BoardDetection d;
        try {
            d = detectBoard(views[i].image, board);
        } catch (const cv::Exception& e) {
            return Error{Error::Code::Internal, views[i].name + ": board detection failed: " + e.msg};
        }
        report.markers = d.markers;
        report.corners = static_cast<int>(d.corners.size());
        if (d.markers > 0) ++with_markers;
        if (d.markers == 0) {
            report.problem = "no board marker found";
        } else if (report.corners < options.min_corners) {
            report.problem =
                std::to_string(report.corners) + " corners (need " + std::to_string(options.min_corners) + ")";
        } else if (!spansTwoLines(d.ids, spec.squares_x - 1)) {
            report.problem = "its corners lie on one line of the board";
        } else {
            report.used = true;
            corners.push_back(std::move(d.corners));
            corner_ids.push_back(std::move(d.ids));
            used.push_back(i);
        }
        result.views.push_back(std::move(report));
    }
    if (with_markers == 0) {
        return invalidArgument("no ChArUco board found in any of the " + std::to_string(views.size()) +
                               " views (is the board " + result.board +
                               "? its dictionary and square count must match the print)");
    }
    if (static_cast<int>(used.size()) < options.min_views) {
        std::string why;
        for (const auto& r : result.views) {
            if (!r.used) why += "; " + r.name + ": " + r.problem;
        }
        return invalidArgument("only " + std::to_string(used.size()) + " of " + std::to_string(views.size()) +
                               " views show enough of the board (need " + std::to_string(options.min_views) + ")" +
                               why);
    }

    cv::Mat camera_matrix, distortion, std_intrinsics, std_extrinsics, per_view;
    std::vector<cv::Mat> rvecs, tvecs;
    try {
        result.rms_px =
            cv::aruco::calibrateCameraCharuco(corners, corner_ids, *made, result.image_size, camera_matrix, distortion,
                                              rvecs, tvecs, std_intrinsics, std_extrinsics, per_view);
    } catch (const cv::Exception& e) { return Error{Error::Code::Internal, "calibration failed: " + e.msg}; }
    camera_matrix.convertTo(camera_matrix, CV_64F);
    result.camera_matrix = cv::Matx33d(camera_matrix);
    distortion.convertTo(distortion, CV_64F);
    result.distortion.assign(distortion.begin<double>(), distortion.end<double>());
    if (!std::isfinite(result.rms_px) || !(result.fx() > 0) || !(result.fy() > 0)) {
        return Error{Error::Code::Internal, "calibration did not converge (RMS " + std::to_string(result.rms_px) +
                                                " px): take more views, tilted in different directions"};
    }
    for (std::size_t k = 0; k < used.size(); ++k)
        result.views[used[k]].rms_px = per_view.at<double>(static_cast<int>(k));
    if (std_intrinsics.total() >= 4 + result.distortion.size()) {
        std_intrinsics.convertTo(std_intrinsics, CV_64F);
        const auto* s = std_intrinsics.ptr<double>();
        IntrinsicsStdDev sd{s[0], s[1], s[2], s[3], std::vector<double>(s + 4, s + 4 + result.distortion.size())};
        result.std_dev = sd;
    }
    result.coverage = coverageOf(corners, result.image_size, options.coverage_columns);
    return result;
}

json calibrationJson(const CameraCalibration& c) {
    json j;
    j["format"] = kCalibrationFormat;
    j["image_size"] = {{"width", c.image_size.width}, {"height", c.image_size.height}};
    json k = json::array();
    for (int r = 0; r < 3; ++r)
        k.push_back({c.camera_matrix(r, 0), c.camera_matrix(r, 1), c.camera_matrix(r, 2)});
    j["camera_matrix"] = k;
    j["distortion_model"] = "opencv";
    j["distortion"] = c.distortion;
    j["rms_px"] = c.rms_px;
    if (!c.board.empty()) j["board"] = c.board;
    if (c.std_dev) {
        j["std_dev"] = {{"fx", c.std_dev->fx},
                        {"fy", c.std_dev->fy},
                        {"cx", c.std_dev->cx},
                        {"cy", c.std_dev->cy},
                        {"distortion", c.std_dev->distortion}};
    }
    if (c.coverage.columns > 0) {
        json cells = json::array();
        for (int r = 0; r < c.coverage.rows; ++r) {
            const auto begin =
                c.coverage.corners_per_cell.begin() + static_cast<std::ptrdiff_t>(r * c.coverage.columns);
            cells.push_back(std::vector<int>(begin, begin + c.coverage.columns));
        }
        j["coverage"] = {{"fraction", c.coverage.fraction},
                         {"columns", c.coverage.columns},
                         {"rows", c.coverage.rows},
                         {"corners_per_cell", cells}};
    }
    json views = json::array();
    for (const auto& v : c.views) {
        json o{{"name", v.name}, {"markers", v.markers}, {"corners", v.corners}, {"used", v.used}};
        if (v.used) {
            o["rms_px"] = v.rms_px;
        } else {
            o["problem"] = v.problem;
        }
        views.push_back(o);
    }
    j["views"] = views;
    return j;
}

Expected<CameraCalibration> calibrationFromJson(const json& j) {
    auto bad = [](const std::string& why) { return invalidArgument("calibration: " + why); };
    if (!j.is_object()) return bad("not a JSON object");
    Reader rd;
    CameraCalibration c;
    const json* format = rd.field(j, "format", "");
    if (format == nullptr) return bad(rd.error);
    if (!format->is_string()) return bad("'format' must be a string");
    const std::string f = format->get<std::string>();
    if (f != kCalibrationFormat) {
        if (f.rfind("fima-calibration/", 0) == 0) {
            return bad("format version '" + f + "' is not supported (this fima reads " + kCalibrationFormat + ")");
        }
        return bad("format '" + f + "' is not a FiMa calibration (expected " + kCalibrationFormat + ")");
    }

    const json* size = rd.field(j, "image_size", "");
    if (size == nullptr) return bad(rd.error);
    if (!size->is_object()) return bad("'image_size' must be an object with width and height");
    const json* w = rd.field(*size, "width", "image_size.");
    const json* h = rd.field(*size, "height", "image_size.");
    if (w == nullptr || h == nullptr || !rd.integer(*w, "image_size.width", 1, 65535, c.image_size.width) ||
        !rd.integer(*h, "image_size.height", 1, 65535, c.image_size.height)) {
        return bad(rd.error);
    }

    const json* k = rd.field(j, "camera_matrix", "");
    if (k == nullptr) return bad(rd.error);
    if (!k->is_array() || k->size() != 3) return bad("'camera_matrix' must be 3 rows of 3 numbers");
    for (int r = 0; r < 3; ++r) {
        std::vector<double> row;
        const std::string name = "camera_matrix[" + std::to_string(r) + "]";
        if (!rd.numbers((*k)[static_cast<std::size_t>(r)], name, row)) return bad(rd.error);
        if (row.size() != 3) return bad("'" + name + "' must hold 3 numbers");
        for (int col = 0; col < 3; ++col)
            c.camera_matrix(r, col) = row[static_cast<std::size_t>(col)];
    }
    const cv::Matx33d& m = c.camera_matrix;
    if (!(m(0, 0) > 0) || !(m(1, 1) > 0)) return bad("focal lengths fx and fy must be positive");
    if (m(0, 1) != 0) return bad("camera_matrix[0][1] (skew) must be 0");
    if (m(1, 0) != 0 || m(2, 0) != 0 || m(2, 1) != 0 || m(2, 2) != 1) {
        return bad("camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]");
    }
    if (m(0, 2) < 0 || m(0, 2) > c.image_size.width || m(1, 2) < 0 || m(1, 2) > c.image_size.height) {
        return bad("the principal point (cx, cy) must lie inside the " + sizeText(c.image_size) + " image");
    }

    if (const json* model = rd.field(j, "distortion_model", "", false); model != nullptr) {
        if (!model->is_string() || model->get<std::string>() != "opencv") {
            return bad("'distortion_model' must be \"opencv\"");
        }
    }
    const json* d = rd.field(j, "distortion", "");
    if (d == nullptr || !rd.numbers(*d, "distortion", c.distortion)) return bad(rd.error);
    if (!validDistortionSize(c.distortion.size())) {
        return bad("'distortion' must hold 4, 5, 8, 12 or 14 coefficients (got " + std::to_string(c.distortion.size()) +
                   ")");
    }
    const json* rms = rd.field(j, "rms_px", "");
    if (rms == nullptr || !rd.nonNegative(*rms, "rms_px", c.rms_px)) return bad(rd.error);

    if (const json* board = rd.field(j, "board", "", false); board != nullptr) {
        if (!board->is_string()) return bad("'board' must be a spec string");
        auto spec = parseBoardSpec(board->get<std::string>());
        if (!spec) return bad(spec.error().message);
        c.board = board->get<std::string>();
    }
    if (const json* sd = rd.field(j, "std_dev", "", false); sd != nullptr) {
        if (!sd->is_object()) return bad("'std_dev' must be an object");
        IntrinsicsStdDev s;
        for (auto [name, out] :
             {std::pair{"fx", &s.fx}, std::pair{"fy", &s.fy}, std::pair{"cx", &s.cx}, std::pair{"cy", &s.cy}}) {
            const json* v = rd.field(*sd, name, "std_dev.");
            if (v == nullptr || !rd.nonNegative(*v, std::string("std_dev.") + name, *out)) return bad(rd.error);
        }
        const json* sdd = rd.field(*sd, "distortion", "std_dev.");
        if (sdd == nullptr || !rd.numbers(*sdd, "std_dev.distortion", s.distortion)) return bad(rd.error);
        if (s.distortion.size() != c.distortion.size()) {
            return bad("'std_dev.distortion' must hold as many values as 'distortion'");
        }
        c.std_dev = s;
    }
    if (const json* cov = rd.field(j, "coverage", "", false); cov != nullptr) {
        if (!cov->is_object()) return bad("'coverage' must be an object");
        const json* fr = rd.field(*cov, "fraction", "coverage.");
        const json* cols = rd.field(*cov, "columns", "coverage.");
        const json* rows = rd.field(*cov, "rows", "coverage.");
        const json* cells = rd.field(*cov, "corners_per_cell", "coverage.");
        if (fr == nullptr || cols == nullptr || rows == nullptr || cells == nullptr ||
            !rd.nonNegative(*fr, "coverage.fraction", c.coverage.fraction) ||
            !rd.integer(*cols, "coverage.columns", 1, 64, c.coverage.columns) ||
            !rd.integer(*rows, "coverage.rows", 1, 64, c.coverage.rows)) {
            return bad(rd.error);
        }
        if (c.coverage.fraction > 1) return bad("'coverage.fraction' must be from 0 to 1");
        if (!cells->is_array() || cells->size() != static_cast<std::size_t>(c.coverage.rows)) {
            return bad("'coverage.corners_per_cell' must hold 'coverage.rows' rows");
        }
        for (const auto& row : *cells) {
            if (!row.is_array() || row.size() != static_cast<std::size_t>(c.coverage.columns)) {
                return bad("each row of 'coverage.corners_per_cell' must hold 'coverage.columns' counts");
            }
            for (const auto& n : row) {
                int count = 0;
                if (!rd.integer(n, "coverage.corners_per_cell[]", 0, 1 << 30, count)) return bad(rd.error);
                c.coverage.corners_per_cell.push_back(count);
            }
        }
    }
    if (const json* views = rd.field(j, "views", "", false); views != nullptr) {
        if (!views->is_array()) return bad("'views' must be an array");
        for (std::size_t i = 0; i < views->size(); ++i) {
            const json& v = (*views)[i];
            const std::string where = "views[" + std::to_string(i) + "].";
            if (!v.is_object()) return bad("'views[" + std::to_string(i) + "]' must be an object");
            ViewReport r;
            const json* name = rd.field(v, "name", where);
            const json* markers = rd.field(v, "markers", where);
            const json* corners = rd.field(v, "corners", where);
            const json* used = rd.field(v, "used", where);
            if (name == nullptr || markers == nullptr || corners == nullptr || used == nullptr) return bad(rd.error);
            if (!name->is_string()) return bad("'" + where + "name' must be a string");
            if (!used->is_boolean()) return bad("'" + where + "used' must be true or false");
            if (!rd.integer(*markers, where + "markers", 0, 1 << 20, r.markers) ||
                !rd.integer(*corners, where + "corners", 0, 1 << 20, r.corners)) {
                return bad(rd.error);
            }
            r.name = name->get<std::string>();
            r.used = used->get<bool>();
            if (r.used) {
                const json* e = rd.field(v, "rms_px", where);
                if (e == nullptr || !rd.nonNegative(*e, where + "rms_px", r.rms_px)) return bad(rd.error);
            } else if (const json* p = rd.field(v, "problem", where, false); p != nullptr) {
                if (!p->is_string()) return bad("'" + where + "problem' must be a string");
                r.problem = p->get<std::string>();
            }
            c.views.push_back(std::move(r));
        }
    }
    return c;
}

Expected<CameraCalibration> parseCalibration(std::string_view text) {
    // A file from outside: within the JSON limits before anything is built (bounded_json.hpp).
    auto j = parseBoundedJson(text);
    if (!j) {
        const std::string& why = j.error().message;
        return invalidArgument("calibration: " + (isJsonLimitError(why) ? why : "not valid JSON (" + why + ")"));
    }
    return calibrationFromJson(*j);
}

CameraCalibration calibrationOfModel(const sim::CameraModel& camera) {
    CameraCalibration c;
    c.image_size = {camera.width, camera.height};
    c.camera_matrix = camera.matrix();
    c.distortion = camera.distortion();
    return c;
}

} // namespace fima::calib
