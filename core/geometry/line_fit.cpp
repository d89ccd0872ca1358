#include "core/geometry/line_fit.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

namespace fima::geometry {
namespace {

// The weighted total least-squares line: through the weighted centroid, along the principal axis
// of the weighted scatter.
cv::Vec4d weightedLine(std::span<const cv::Point2f> points, const std::vector<float>& w) {
    double sw = 0, sx = 0, sy = 0;
    for (std::size_t i = 0; i < points.size(); ++i) {
        sw += w[i];
        sx += w[i] * points[i].x;
        sy += w[i] * points[i].y;
    }
    const double cx = sx / sw, cy = sy / sw;
    double sxx = 0, sxy = 0, syy = 0;
    for (std::size_t i = 0; i < points.size(); ++i) {
        const double dx = points[i].x - cx, dy = points[i].y - cy;
        sxx += w[i] * dx * dx;
        sxy += w[i] * dx * dy;
        syy += w[i] * dy * dy;
    }
    // The eigenvector of the larger eigenvalue, from whichever of its two forms is the longer
    // (the angle atan2(2 sxy, sxx - syy) / 2, without the trigonometry), pointing to +x.
    const double half_gap = 0.5 * (sxx - syy);
    const double larger = 0.5 * (sxx + syy) + std::sqrt(half_gap * half_gap + sxy * sxy);
    double vx = larger - syy, vy = sxy;
    if (std::abs(vx) + std::abs(vy) < std::abs(sxy) + std::abs(larger - sxx)) {
        vx = sxy;
        vy = larger - sxx;
    }
    const double norm = std::hypot(vx, vy);
    if (norm == 0) return {1, 0, cx, cy}; // every point the same
    if (vx < 0 || (vx == 0 && vy < 0)) {
        vx = -vx;
        vy = -vy;
    }
    return {vx / norm, vy / norm, cx, cy};
}

double distance(const cv::Point2f& p, const cv::Vec4d& line) {
    return std::abs((p.x - line[2]) * line[1] - (p.y - line[3]) * line[0]);
}

// The sum of the points' distances from `line`.
double sumOfDistances(std::span<const cv::Point2f> points, const cv::Vec4d& line) {
    double sum = 0;
    for (const auto& p : points)
        sum += distance(p, line);
    return sum;
}

} // namespace

cv::Vec4f fitLineHuber(std::span<const cv::Point2f> points, std::vector<float>& weights) {
    constexpr double kHuber = 1.345; // cv::fitLine's DIST_HUBER constant at param 0
    const std::size_t n = points.size();
    // The starts, as cv::fitLine's: least-squares lines of subsets of the points (all of them up
    // to 10 points, as cv::fitLine's 10-point subsets then are), and beyond 10 also of two thirds
    // of them at either end and in the middle, one of which misses a run of displaced points at
    // an end (cv::fitLine draws 20 random subsets of 10 points instead).
    struct Window {
        std::size_t begin, end;
    };
    std::array<Window, 4> windows{Window{0, n}, Window{0, 2 * n / 3}, Window{n / 3, n}, Window{n / 6, n - n / 6}};
    const std::size_t starts = n > 10 ? windows.size() : 1;
    cv::Vec4d best;
    double best_sum = std::numeric_limits<double>::infinity();
    for (std::size_t s = 0; s < starts; ++s) {
        weights.assign(n, 0.0F);
        std::fill(weights.begin() + static_cast<std::ptrdiff_t>(windows[s].begin),
                  weights.begin() + static_cast<std::ptrdiff_t>(windows[s].end), 1.0F);
        cv::Vec4d line = weightedLine(points, weights);
        // Rounds of Huber-reweighted least squares over all the points; the answer is the line of
        // the smallest sum of distances seen, the starts' included (cv::fitLine's choice).
        for (int round = 0;; ++round) {
            const double sum = sumOfDistances(points, line);
            if (sum < best_sum) {
                best_sum = sum;
                best = line;
            }
            if (round == 50) break;
            for (std::size_t i = 0; i < n; ++i) {
                const double d = distance(points[i], line);
                weights[i] = d <= kHuber ? 1.0F : static_cast<float>(kHuber / d);
            }
            const cv::Vec4d next = weightedLine(points, weights);
            const double cross = std::abs(next[0] * line[1] - next[1] * line[0]);
            const double shift = std::abs((next[2] - line[2]) * line[1] - (next[3] - line[3]) * line[0]);
            line = next;
            if (cross < 1e-3 && shift < 1e-2) {
                const double last = sumOfDistances(points, line);
                if (last < best_sum) {
                    best_sum = last;
                    best = line;
                }
                break;
            }
        }
        // Every point within a quarter pixel of the first start's line: no point is displaced
        // (an occluder's edge) that a start on a subset could leave out, and the other starts
        // come back to this line.
        constexpr double kClean = 0.25;
        if (s == 0 && std::all_of(points.begin(), points.end(),
                                  [&](const cv::Point2f& p) { return distance(p, best) <= kClean; })) {
            break;
        }
    }
    return {static_cast<float>(best[0]), static_cast<float>(best[1]), static_cast<float>(best[2]),
            static_cast<float>(best[3])};
}

} // namespace fima::geometry
