#include "core/geometry/warp.hpp"

#include <algorithm>
#include <climits>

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

void warpPerspectiveLinear(const cv::Mat& src, cv::Mat& dst, const cv::Matx33d& to_src, cv::Size size,
                           WarpCells cells) {
    CV_Assert(src.type() == CV_8UC1 && !src.empty());
    dst.create(size, CV_8UC1);
    constexpr int kBits = 5, kTab = 1 << kBits; // INTER_BITS: 1/32 px
    constexpr int kBlock = 32;
    const double* m = to_src.val;
    CV_Assert(cells.period >= 1 && cells.from >= 0 && cells.from < cells.to && cells.to <= cells.period);
    const auto wanted = [&](int v) {
        const int r = v % cells.period;
        return r >= cells.from && r < cells.to;
    };
    const int w = src.cols, h = src.rows;
    // OpenCV's blocks: their origin enters the floating-point sums.
    int bh = std::min(kBlock / 2, size.height);
    const int bw = std::min(kBlock * kBlock / bh, size.width);
    bh = std::min(kBlock * kBlock / bw, size.height);
    for (int y = 0; y < size.height; y += bh) {
        for (int x = 0; x < size.width; x += bw) {
            const int rows = std::min(bh, size.height - y), cols = std::min(bw, size.width - x);
            for (int y1 = 0; y1 < rows; ++y1) {
                if (!wanted(y + y1)) continue;
                uchar* out = dst.ptr<uchar>(y + y1) + x;
                const double x0 = m[0] * x + m[1] * (y + y1) + m[2];
                const double yy0 = m[3] * x + m[4] * (y + y1) + m[5];
                const double w0 = m[6] * x + m[7] * (y + y1) + m[8];
                int phase = x % cells.period; // (x + x1) % period, kept without a division per pixel
                for (int x1 = 0; x1 < cols; ++x1, phase = phase + 1 == cells.period ? 0 : phase + 1) {
                    if (phase < cells.from || phase >= cells.to) continue;
                    double wd = w0 + m[6] * x1;
                    wd = wd != 0 ? kTab / wd : 0;
                    const double fx = std::max(static_cast<double>(INT_MIN),
                                               std::min(static_cast<double>(INT_MAX), (x0 + m[0] * x1) * wd));
                    const double fy = std::max(static_cast<double>(INT_MIN),
                                               std::min(static_cast<double>(INT_MAX), (yy0 + m[3] * x1) * wd));
                    const int ix = cvRound(fx), iy = cvRound(fy);
                    const int sx = cv::saturate_cast<short>(ix >> kBits), sy = cv::saturate_cast<short>(iy >> kBits);
                    const int ax = ix & (kTab - 1), ay = iy & (kTab - 1);
                    // Bilinear weights (32 - a) * (32 - b) * 32 etc.: exact in 15 bits, summing to 2^15.
                    const int w00 = (kTab - ax) * (kTab - ay) * kTab, w01 = ax * (kTab - ay) * kTab;
                    const int w10 = (kTab - ax) * ay * kTab, w11 = ax * ay * kTab;
                    const int cx0 = std::clamp(sx, 0, w - 1), cx1 = std::clamp(sx + 1, 0, w - 1);
                    const uchar* r0 = src.ptr<uchar>(std::clamp(sy, 0, h - 1));
                    const uchar* r1 = src.ptr<uchar>(std::clamp(sy + 1, 0, h - 1));
                    const int v = r0[cx0] * w00 + r0[cx1] * w01 + r1[cx0] * w10 + r1[cx1] * w11;
                    out[x1] = cv::saturate_cast<uchar>((v + (1 << 14)) >> 15);
                }
            }
        }
    }
}

} // namespace fima::geometry
