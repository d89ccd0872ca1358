#include "core/pose/pattern_points.hpp"

#include "core/detect/dah/dah_layout.hpp"

namespace fima::pose {
namespace {

void addQuad(Correspondences& out, const std::array<cv::Point2f, 4>& grid, double unit_mm,
             const detect::Corners& image) {
    for (std::size_t c = 0; c < 4; ++c) {
        out.object.emplace_back(grid[c].x * unit_mm, grid[c].y * unit_mm, 0.0);
        out.image.emplace_back(image[c].x, image[c].y);
    }
}

} // namespace

Correspondences patternCorrespondences(const detect::PatternDetection& pattern, double size_mm, CornerSet set) {
    using detect::DahCell;
    using detect::dahCellCorners;
    Correspondences out;
    out.extent_mm = size_mm;
    const double unit = size_mm / marker::dah::kGridUnits;
    if (set == CornerSet::OuterOnly) {
        addQuad(out, detect::dahOuterCorners(), unit, pattern.outer);
        return out;
    }
    if (pattern.dm_top_left) addQuad(out, dahCellCorners(DahCell::TopLeft), unit, pattern.dm_top_left->box);
    if (pattern.aruco_top_right)
        addQuad(out, dahCellCorners(DahCell::TopRight), unit, pattern.aruco_top_right->corners);
    if (pattern.dm_bottom_right) addQuad(out, dahCellCorners(DahCell::BottomRight), unit, pattern.dm_bottom_right->box);
    if (pattern.aruco_bottom_left)
        addQuad(out, dahCellCorners(DahCell::BottomLeft), unit, pattern.aruco_bottom_left->corners);
    return out;
}

Correspondences squareCorrespondences(const detect::Corners& corners, double side_mm) {
    Correspondences out;
    out.extent_mm = side_mm;
    const auto h = static_cast<float>(side_mm / 2);
    addQuad(out, {cv::Point2f(-h, h), cv::Point2f(h, h), cv::Point2f(h, -h), cv::Point2f(-h, -h)}, 1.0, corners);
    return out;
}

} // namespace fima::pose
