#include "server/light/exposure_controller.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>

namespace fima::server {
namespace {

std::string format(const char* fmt, double a, double b) {
    char buf[96];
    std::snprintf(buf, sizeof buf, fmt, a, b);
    return buf;
}

// Exposure x brightness shared out: brightness first at the shortest exposure, then exposure.
ExposureSettings split(const ExposureControlOptions& o, double u) {
    ExposureSettings s;
    s.brightness = std::clamp(u / o.min_exposure_us, o.min_brightness, o.max_brightness);
    s.exposure_us = std::clamp(u / s.brightness, o.min_exposure_us, o.max_exposure_us);
    return s;
}

} // namespace

ExposureMeasurement measureExposure(const cv::Mat& gray, const detect::DetectionResult& detections) {
    ExposureMeasurement m;
    double sum = 0;
    int n = 0;
    for (const auto& a : detections.arucos) {
        sum += a.contrast;
        ++n;
    }
    for (const auto& d : detections.data_matrices) {
        sum += d.contrast;
        ++n;
    }
    if (n > 0) m.contrast = sum / n;
    if (gray.empty() || gray.type() != CV_8UC1) return m;
    double total = 0;
    std::size_t samples = 0, saturated = 0;
    for (int y = 0; y < gray.rows; y += 4) {
        const auto* row = gray.ptr<std::uint8_t>(y);
        for (int x = 0; x < gray.cols; x += 4) {
            total += row[x];
            saturated += row[x] == 255 ? 1 : 0;
            ++samples;
        }
    }
    m.level = total / static_cast<double>(samples);
    m.saturated_share = static_cast<double>(saturated) / static_cast<double>(samples);
    return m;
}

Status validate(const ExposureControlOptions& o) {
    for (double v : {o.target_contrast, o.contrast_band, o.target_level, o.level_band, o.max_saturated_share, o.damping,
                     o.max_step, o.min_exposure_us, o.max_exposure_us, o.min_brightness, o.max_brightness}) {
        if (!std::isfinite(v)) return invalidArgument("exposure control settings must be finite");
    }
    if (o.target_contrast <= 0 || o.target_contrast > 255 || o.target_level <= 0 || o.target_level > 255) {
        return invalidArgument("exposure control targets must be in (0, 255]");
    }
    if (o.contrast_band < 0 || o.contrast_band >= 1 || o.level_band < 0 || o.level_band >= 1) {
        return invalidArgument("exposure control bands must be in [0, 1)");
    }
    if (o.max_saturated_share < 0 || o.max_saturated_share > 1) {
        return invalidArgument("exposure control saturated share must be in 0..1");
    }
    if (o.damping <= 0 || o.damping > 1) return invalidArgument("exposure control damping must be in (0, 1]");
    if (o.max_step <= 1) return invalidArgument("exposure control step must be > 1");
    if (o.min_exposure_us <= 0 || o.max_exposure_us < o.min_exposure_us) {
        return invalidArgument("exposure limits must satisfy 0 < min <= max");
    }
    if (o.min_brightness <= 0 || o.max_brightness > 1 || o.max_brightness < o.min_brightness) {
        return invalidArgument("brightness limits must satisfy 0 < min <= max <= 1");
    }
    return Done{};
}

ExposureDecision nextExposure(const ExposureControlOptions& o, const ExposureSettings& taken_with,
                              const ExposureMeasurement& m) {
    const double u_min = o.min_exposure_us * o.min_brightness, u_max = o.max_exposure_us * o.max_brightness;
    const double u = std::clamp(taken_with.exposure_us * taken_with.brightness, u_min, u_max);
    ExposureDecision d;
    double ratio = 1; // wanted / measured
    double band = 0;
    if (m.saturated_share > o.max_saturated_share) {
        ratio = 1 / o.max_step;
        d.reason =
            format("saturated %.1f%% of the frame (max %.1f%%)", 100 * m.saturated_share, 100 * o.max_saturated_share);
    } else if (m.contrast) {
        ratio = o.target_contrast / std::max(*m.contrast, 1.0);
        band = o.contrast_band;
        d.reason = format("contrast %.0f for target %.0f", *m.contrast, o.target_contrast);
    } else {
        ratio = o.target_level / std::max(m.level, 1.0);
        band = o.level_band;
        d.reason = format("no pattern, level %.0f for target %.0f", m.level, o.target_level);
    }
    if (!std::isfinite(ratio)) ratio = 1;
    if (ratio <= 1 + band && ratio >= 1 / (1 + band)) {
        d.settings = taken_with;
        d.reason += ": in band";
        return d;
    }
    const double step = std::clamp(std::pow(ratio, o.damping), 1 / o.max_step, o.max_step);
    const double wanted = u * step;
    const double next = std::clamp(wanted, u_min, u_max);
    d.at_limit = next != wanted;
    d.settings = split(o, next);
    d.changed = std::abs(next - u) > 1e-9 * u || d.settings.exposure_us != taken_with.exposure_us ||
                d.settings.brightness != taken_with.brightness;
    return d;
}

} // namespace fima::server
