#include "core/detect/canonical.hpp"

#include "core/geometry/quad.hpp"
#include "core/geometry/warp.hpp"

namespace fima::detect {

int canonicalCellMeans(const ImagePyramid& pyramid, const Quad& quad, CanonicalGrid grid, double min_px_per_side,
                       std::span<float> means) {
    CV_Assert(grid.grid > 2 * grid.ring && grid.ring >= 0 && grid.px >= 4 &&
              means.size() >= static_cast<std::size_t>(grid.grid) * static_cast<std::size_t>(grid.grid));
    const double quad_side = geometry::quadMeanSide(quad);
    int level = 0;
    while (level + 1 < static_cast<int>(pyramid.levels.size()) &&
           quad_side / pyramid.scale(level + 1) >= min_px_per_side) {
        ++level;
    }
    const double s = pyramid.scale(level);
    const int side = grid.grid * grid.px;
    const double inset = grid.ring * grid.px;
    std::array<cv::Point2f, 4> src;
    for (std::size_t i = 0; i < 4; ++i) {
        src[i] = cv::Point2f(static_cast<float>((quad[i].x + 0.5) / s - 0.5),
                             static_cast<float>((quad[i].y + 0.5) / s - 0.5));
    }
    // Canonical px -> the unit square (the quad's corners sit at inset - 0.5 and side - inset -
    // 0.5, pixel centres) -> the level's px.
    const double lo = inset - 0.5, extent = side - 2 * inset;
    const cv::Matx33d to_unit(1 / extent, 0, -lo / extent, 0, 1 / extent, -lo / extent, 0, 0, 1);
    const cv::Matx33d h = geometry::unitSquareTo(src) * to_unit;
    const cv::Mat& img = pyramid.levels[static_cast<std::size_t>(level)];
    const int q = grid.px / 4, span = grid.px - 2 * q;
    const double per_cell = 1.0 / (span * span);
    // Where the whole canonical square maps inside the image (its corners do, with w > 0: the
    // map of a convex square is convex), the samples need no clamping.
    const auto mapsInside = [&](double x, double y) {
        const double w = h(2, 0) * x + h(2, 1) * y + h(2, 2);
        if (!(w > 0)) return false;
        const double sx = (h(0, 0) * x + h(0, 1) * y + h(0, 2)) / w, sy = (h(1, 0) * x + h(1, 1) * y + h(1, 2)) / w;
        return sx >= 0 && sy >= 0 && sx <= img.cols - 1.001 && sy <= img.rows - 1.001;
    };
    const bool inside = mapsInside(0, 0) && mapsInside(side, 0) && mapsInside(side, side) && mapsInside(0, side);
    const uchar* const data = img.data;
    const auto row_step = static_cast<std::ptrdiff_t>(img.step);
    for (int r = 0; r < grid.grid; ++r) {
        for (int c = 0; c < grid.grid; ++c) {
            double sum = 0;
            for (int y = r * grid.px + q; y < r * grid.px + q + span; ++y) {
                const double x0 = c * grid.px + q;
                // Homogeneous source coordinates of (x0, y), stepped along the row.
                double u = h(0, 0) * x0 + h(0, 1) * y + h(0, 2), v = h(1, 0) * x0 + h(1, 1) * y + h(1, 2),
                       w = h(2, 0) * x0 + h(2, 1) * y + h(2, 2);
                for (int x = 0; x < span; ++x, u += h(0, 0), v += h(1, 0), w += h(2, 0)) {
                    const double inv = w != 0 ? 1 / w : 0;
                    if (!inside) {
                        sum += geometry::bilinearAt(img, u * inv, v * inv);
                        continue;
                    }
                    sum += geometry::bilinearInside(data, row_step, u * inv, v * inv);
                }
            }
            means[static_cast<std::size_t>(r * grid.grid + c)] = static_cast<float>(sum * per_cell);
        }
    }
    return level;
}

} // namespace fima::detect
