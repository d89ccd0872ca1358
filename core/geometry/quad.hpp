// Small geometry of image quads (four corners, OpenCV pixel convention) and grey sampling, shared
// by the detector's stages.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>

#include <opencv2/core.hpp>

namespace fima::geometry {

inline cv::Point2f quadCentre(const std::array<cv::Point2f, 4>& q) { return (q[0] + q[1] + q[2] + q[3]) * 0.25F; }

inline double quadMeanSide(const std::array<cv::Point2f, 4>& q) {
    double s = 0;
    for (std::size_t i = 0; i < 4; ++i)
        s += cv::norm(q[i] - q[(i + 1) % 4]);
    return s / 4;
}

// The quad's area, signed: positive when its corners run clockwise in the image (y down).
inline double quadArea(const std::array<cv::Point2f, 4>& q) {
    double a = 0;
    for (std::size_t i = 0; i < 4; ++i) {
        const auto& p = q[i];
        const auto& n = q[(i + 1) % 4];
        a += static_cast<double>(p.x) * n.y - static_cast<double>(n.x) * p.y;
    }
    return a / 2;
}

// Whether `p` lies inside the convex quad `q` or on its border, whichever way its corners run.
inline bool insideConvexQuad(const std::array<cv::Point2f, 4>& q, cv::Point2f p) {
    int turn = 0; // the side of the edges `p` was seen on: 1 left, -1 right, 0 none yet
    for (std::size_t i = 0; i < 4; ++i) {
        const cv::Point2f e = q[(i + 1) % 4] - q[i], v = p - q[i];
        const float cross = e.x * v.y - e.y * v.x;
        const int side = cross > 0 ? 1 : (cross < 0 ? -1 : 0);
        if (side == 0) continue;
        if (turn != 0 && side != turn) return false;
        turn = side;
    }
    return true;
}

// The quad's corners starting at corner `first` (0..3), in the same turning order.
inline std::array<cv::Point2f, 4> startingAt(const std::array<cv::Point2f, 4>& q, int first) {
    std::array<cv::Point2f, 4> c;
    for (std::size_t i = 0; i < 4; ++i)
        c[i] = q[(i + static_cast<std::size_t>(first)) % 4];
    return c;
}

// Bilinear value of a one-channel image (8-bit by default, or of `Pixel`) at (x, y) in OpenCV's
// pixel convention, clamped to it.
// A coordinate that is not a number (a degenerate homography's) clamps to 0, not to an index.
template <class Pixel = uchar>
inline float bilinearAt(const cv::Mat& img, double x, double y) {
    const auto clampTo = [](double v, double hi) { return v > 0 ? (v < hi ? v : hi) : 0.0; };
    x = clampTo(x, img.cols - 1.001);
    y = clampTo(y, img.rows - 1.001);
    const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
    const double fx = x - x0, fy = y - y0;
    const Pixel* r0 = img.ptr<Pixel>(y0);
    const Pixel* r1 = img.ptr<Pixel>(y0 + 1);
    return static_cast<float>((r0[x0] * (1 - fx) + r0[x0 + 1] * fx) * (1 - fy) +
                              (r1[x0] * (1 - fx) + r1[x0 + 1] * fx) * fy);
}

// Bilinear value of an 8-bit image at (x, y), with (x, y) known to lie in [0, cols - 1.001] x
// [0, rows - 1.001] (no clamping: for loops that checked their whole span once); the weights in
// float, the fractions in the coordinates' own type.
template <class T>
inline float bilinearInside(const uchar* data, std::ptrdiff_t row_step, T x, T y) {
    const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
    const auto fx = static_cast<float>(x - static_cast<T>(x0)), fy = static_cast<float>(y - static_cast<T>(y0));
    const uchar* r0 = data + y0 * row_step + x0;
    const uchar* r1 = r0 + row_step;
    const float top = static_cast<float>(r0[0]) + (static_cast<float>(r0[1]) - static_cast<float>(r0[0])) * fx;
    const float bottom = static_cast<float>(r1[0]) + (static_cast<float>(r1[1]) - static_cast<float>(r1[0])) * fx;
    return top + (bottom - top) * fy;
}

} // namespace fima::geometry
