#include "server/store/calibration_json.hpp"

#include <array>
#include <cmath>
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

#include "core/calib/calibration.hpp"

namespace fima::server {
namespace {

using nlohmann::json;

bool finiteNumber(const json& v) { return v.is_number() && std::isfinite(v.get<double>()); }

Error bad(const std::string& what) { return invalidArgument("calibration: " + what); }

} // namespace

Status validateCalibrationJson(const json& c) {
    if (!c.is_object()) return bad("expected a JSON object");
    if (!c.contains("format") || c["format"] != kCalibrationFormat) {
        return bad(std::string("\"format\" must be \"") + kCalibrationFormat + "\"");
    }
    const auto size = c.find("image_size");
    if (size == c.end() || !size->is_object()) return bad("\"image_size\" must be {\"width\": w, \"height\": h}");
    std::array<std::int64_t, 2> wh{};
    for (int i = 0; i < 2; ++i) {
        const char* name = i == 0 ? "width" : "height";
        const auto v = size->find(name);
        if (v == size->end() || !v->is_number_integer() || v->get<std::int64_t>() < 1 ||
            v->get<std::int64_t>() > 16384) {
            return bad(std::string("image_size.") + name + " must be an integer from 1 to 16384");
        }
        wh[static_cast<std::size_t>(i)] = v->get<std::int64_t>();
    }
    const auto k = c.find("camera_matrix");
    if (k == c.end() || !k->is_array() || k->size() != 3) return bad("\"camera_matrix\" must be 3 rows of 3 numbers");
    std::array<std::array<double, 3>, 3> m{};
    for (std::size_t r = 0; r < 3; ++r) {
        const auto& row = (*k)[r];
        if (!row.is_array() || row.size() != 3) return bad("\"camera_matrix\" must be 3 rows of 3 numbers");
        for (std::size_t col = 0; col < 3; ++col) {
            if (!finiteNumber(row[col])) return bad("camera_matrix holds a value that is not a finite number");
            m[r][col] = row[col].get<double>();
        }
    }
    if (m[0][0] <= 0 || m[1][1] <= 0) return bad("camera_matrix: the focal lengths fx, fy must be positive");
    if (m[0][1] != 0 || m[1][0] != 0 || m[2][0] != 0 || m[2][1] != 0 || m[2][2] != 1) {
        return bad("camera_matrix must be [fx 0 cx; 0 fy cy; 0 0 1]");
    }
    if (m[0][2] < 0 || m[0][2] > static_cast<double>(wh[0]) || m[1][2] < 0 || m[1][2] > static_cast<double>(wh[1])) {
        return bad("camera_matrix: the principal point (cx, cy) must lie inside the image");
    }
    const auto d = c.find("distortion");
    if (d == c.end() || !d->is_array()) return bad("\"distortion\" must be an array of 4, 5, 8, 12 or 14 numbers");
    const std::size_t n = d->size();
    if (n != 4 && n != 5 && n != 8 && n != 12 && n != 14) {
        return bad("\"distortion\" must hold 4, 5, 8, 12 or 14 coefficients, not " + std::to_string(n));
    }
    for (const auto& v : *d) {
        if (!finiteNumber(v)) return bad("distortion holds a value that is not a finite number");
    }
    const auto rms = c.find("rms_px");
    if (rms == c.end() || !finiteNumber(*rms) || rms->get<double>() < 0) {
        return bad("\"rms_px\" must be a finite number >= 0");
    }
    return Done{};
}

CalibrationSummary summarizeCalibration(const json& calibration) {
    CalibrationSummary s;
    auto c = calib::calibrationFromJson(calibration);
    if (!c) {
        s.problem = c.error().message;
        return s;
    }
    s.usable = true;
    s.width = c->image_size.width;
    s.height = c->image_size.height;
    s.fx = c->fx();
    s.fy = c->fy();
    s.rms_px = c->rms_px;
    return s;
}

std::string describe(const CalibrationSummary& s) {
    if (!s.usable) return "unusable: " + s.problem;
    const auto fixed = [](double v, int digits) {
        std::array<char, 32> text{};
        std::snprintf(text.data(), text.size(), "%.*f", digits, v);
        return std::string(text.data());
    };
    return std::to_string(s.width) + "x" + std::to_string(s.height) + " px, fx " + fixed(s.fx, 1) + ", rms " +
           fixed(s.rms_px, 3) + " px";
}

} // namespace fima::server
