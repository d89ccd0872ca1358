#include "core/geometry/warp.hpp"

namespace fima::geometry {

cv::Matx33d perspectiveTransform(const std::array<cv::Point2f, 4>& from, const std::array<cv::Point2f, 4>& to) {
    // u = (h0 x + h1 y + h2) / (h6 x + h7 y + 1), v likewise with h3..h5: eight linear equations.
    cv::Matx<double, 8, 8> a = cv::Matx<double, 8, 8>::zeros();
    cv::Matx<double, 8, 1> b;
    for (int i = 0; i < 4; ++i) {
        const cv::Point2f p = from[static_cast<std::size_t>(i)], q = to[static_cast<std::size_t>(i)];
        a(i, 0) = a(i + 4, 3) = p.x;
        a(i, 1) = a(i + 4, 4) = p.y;
        a(i, 2) = a(i + 4, 5) = 1;
        a(i, 6) = -p.x * q.x; // products in float, as cv::getPerspectiveTransform forms them
        a(i, 7) = -p.y * q.x;
        a(i + 4, 6) = -p.x * q.y;
        a(i + 4, 7) = -p.y * q.y;
        b(i) = q.x;
        b(i + 4) = q.y;
    }
    cv::Matx<double, 8, 1> h;
    cv::solve(a, b, h, cv::DECOMP_LU);
    return {h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), 1.0};
}

cv::Matx33d unitSquareTo(const std::array<cv::Point2f, 4>& quad) {
    const double x0 = quad[0].x, y0 = quad[0].y, x1 = quad[1].x, y1 = quad[1].y;
    const double x2 = quad[2].x, y2 = quad[2].y, x3 = quad[3].x, y3 = quad[3].y;
    const double sx = x0 - x1 + x2 - x3, sy = y0 - y1 + y2 - y3;
    double g = 0, h = 0;
    if (sx != 0 || sy != 0) { // not a parallelogram: the projective terms
        const double dx1 = x1 - x2, dx2 = x3 - x2, dy1 = y1 - y2, dy2 = y3 - y2;
        const double det = dx1 * dy2 - dx2 * dy1;
        if (det != 0) {
            g = (sx * dy2 - dx2 * sy) / det;
            h = (dx1 * sy - sx * dy1) / det;
        }
    }
    return {x1 - x0 + g * x1, x3 - x0 + h * x3, x0, y1 - y0 + g * y1, y3 - y0 + h * y3, y0, g, h, 1.0};
}

} // namespace fima::geometry
