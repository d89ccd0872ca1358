#include "core/detect/canonical.hpp"

#include "core/geometry/quad.hpp"
#include "core/geometry/warp.hpp"

namespace fima::detect {

void warpToCanonical(const ImagePyramid& pyramid, const Quad& quad, int side, double inset, double min_px_per_side,
                     CanonicalView& view, geometry::WarpCells cells) {
    const double quad_side = geometry::quadMeanSide(quad);
    int level = 0;
    while (level + 1 < static_cast<int>(pyramid.levels.size()) &&
           quad_side / pyramid.scale(level + 1) >= min_px_per_side) {
        ++level;
    }
    const double s = pyramid.scale(level);
    std::array<cv::Point2f, 4> src, dst;
    const auto lo = static_cast<float>(inset - 0.5), hi = static_cast<float>(side - inset - 0.5);
    dst = {cv::Point2f(lo, lo), cv::Point2f(hi, lo), cv::Point2f(hi, hi), cv::Point2f(lo, hi)};
    for (std::size_t i = 0; i < 4; ++i) {
        src[i] = cv::Point2f(static_cast<float>((quad[i].x + 0.5) / s - 0.5),
                             static_cast<float>((quad[i].y + 0.5) / s - 0.5));
    }
    const cv::Matx33d h = geometry::perspectiveTransform(dst, src);
    view.level = level;
    view.inset = inset;
    geometry::warpPerspectiveLinear(pyramid.levels[static_cast<std::size_t>(level)], view.image, h, {side, side},
                                    cells);
}

} // namespace fima::detect
