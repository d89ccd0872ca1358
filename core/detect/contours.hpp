// Contours of a binary image with their hierarchy, by Suzuki and Abe's border following
// (S. Suzuki, K. Abe, "Topological structural analysis of digitized binary images by border
// following", CVGIP 30(1), 1985): the algorithm behind cv::findContours, with the same result as
// cv::findContours(binary, contours, hierarchy, RETR_TREE, CHAIN_APPROX_SIMPLE) (the same
// contours from the same start points, in the same order, with the same hierarchy), written into
// flat buffers that keep their capacity from one call to the next.
// Thread-safety: a ContourTree is a value; one call per tree at a time.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include <opencv2/core.hpp>

namespace fima::detect {

struct ContourTree {
    // Contour i (in cv::findContours' order) is points[first[i] .. first[i] + count[i]).
    std::vector<cv::Point> points;
    std::vector<int> first, count;
    std::vector<cv::Vec4i> hierarchy; // next, previous, first child, parent (-1: none), as OpenCV's

    [[nodiscard]] int size() const { return static_cast<int>(first.size()); }
    [[nodiscard]] std::span<const cv::Point> contour(int i) const {
        return {points.data() + first[static_cast<std::size_t>(i)],
                static_cast<std::size_t>(count[static_cast<std::size_t>(i)])};
    }

    // Scratch of the tracer (a labelled copy of the image with a zero frame, per-border records).
    std::vector<std::int16_t> labels16; // while the borders fit 16-bit labels
    std::vector<int> labels;
    std::vector<int> parent, first_child, next_sibling, prev_sibling, order, rank, traced_first, traced_count;
    std::vector<char> is_hole;
    std::vector<std::uint64_t> row_turns; // the raster scan's row: where it turns, a bit a pixel
};

// Traces every border of `binary` (CV_8UC1; nonzero is foreground) into `tree`.
void findContourTree(const cv::Mat& binary, ContourTree& tree);

} // namespace fima::detect
