#include "core/detect/image_quality.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

namespace fima::detect {
namespace {

// The grey level below which `share` of the histogram's samples lie.
double percentile(const std::array<int, 256>& histogram, int total, double share) {
    const double want = share * total;
    int seen = 0;
    for (int v = 0; v < 256; ++v) {
        seen += histogram[static_cast<std::size_t>(v)];
        if (seen >= want) return v;
    }
    return 255;
}

} // namespace

ImageQuality measureImageQuality(const cv::Mat& gray) {
    ImageQuality q;
    if (gray.empty() || gray.type() != CV_8UC1 || gray.cols < 4 || gray.rows < 4) return q;
    // Sample points on a grid; at each, the level and the second difference along the row
    // (p[x-1] - 2 p[x] + p[x+1]): on flat ground it is noise alone, with variance 6 sigma^2, and
    // its median absolute value is robust to the edges that a minority of samples fall on.
    constexpr int kCols = 64, kRows = 36, kStrip = 8;
    const int step_x = std::max(1, (gray.cols - 2) / kCols), step_y = std::max(1, gray.rows / kRows);
    std::array<int, 256> histogram{};
    std::array<int, 1021> second{}; // |second difference|: 0..1020
    int seconds = 0;
    int total = 0;
    for (int y = step_y / 2; y < gray.rows; y += step_y) {
        const auto* row = gray.ptr<std::uint8_t>(y);
        for (int x0 = 1 + step_x / 2; x0 + kStrip < gray.cols; x0 += step_x) {
            ++histogram[row[x0]];
            ++total;
            for (int x = x0; x < x0 + kStrip; ++x)
                ++second[static_cast<std::size_t>(std::abs(row[x - 1] - 2 * row[x] + row[x + 1]))];
            seconds += kStrip;
        }
    }
    if (total == 0 || seconds == 0) return q;
    q.white = percentile(histogram, total, 0.98);
    q.black = percentile(histogram, total, 0.02);
    // The median of the integer values, interpolated within its level (the values of a level
    // spread over [v - 0.5, v + 0.5], level 0 over [0, 0.5]).
    double med = 0;
    int below = 0;
    for (std::size_t v = 0; v < second.size(); ++v) {
        if (below + second[v] >= seconds / 2.0) {
            const double lo = v == 0 ? 0.0 : static_cast<double>(v) - 0.5, width = v == 0 ? 0.5 : 1.0;
            med = lo + width * (seconds / 2.0 - below) / std::max(1, second[v]);
            break;
        }
        below += second[v];
    }
    // Median of |N(0, 6 sigma^2)| is 0.6745 sqrt(6) sigma. A floor of 0.1 level: a frame without
    // noise (a rendering) keeps a finite snr().
    q.noise = std::max(0.1, med / (0.6745 * std::sqrt(6.0)));
    return q;
}

} // namespace fima::detect
