// The DAH layout as the detector uses it: the four cells in grid units (a = 1), world frame
// (x right, y up), corners top-left, top-right, bottom-right, bottom-left as printed.
#pragma once

#include <array>

#include <opencv2/core.hpp>

#include "core/marker/marker.hpp"

namespace fima::detect {

enum class DahCell { TopLeft, TopRight, BottomRight, BottomLeft };

inline std::array<cv::Point2f, 4> dahCellCorners(DahCell cell) {
    using marker::dah::kCellUnits;
    using marker::dah::kGapUnits;
    using marker::dah::kGridUnits;
    const int col = (cell == DahCell::TopRight || cell == DahCell::BottomRight) ? 1 : 0;
    const int row = (cell == DahCell::BottomRight || cell == DahCell::BottomLeft) ? 1 : 0;
    const float h = kGridUnits / 2.0F;
    const float x0 = -h + static_cast<float>(col * (kCellUnits + kGapUnits));
    const float y0 = h - static_cast<float>(row * (kCellUnits + kGapUnits));
    const auto c = static_cast<float>(kCellUnits);
    return {cv::Point2f(x0, y0), cv::Point2f(x0 + c, y0), cv::Point2f(x0 + c, y0 - c), cv::Point2f(x0, y0 - c)};
}

// The pattern's outer corners in grid units.
inline std::array<cv::Point2f, 4> dahOuterCorners() {
    const float h = marker::dah::kGridUnits / 2.0F;
    return {cv::Point2f(-h, h), cv::Point2f(h, h), cv::Point2f(h, -h), cv::Point2f(-h, -h)};
}

} // namespace fima::detect
