// Robust straight-line fit of edge points, into a caller's line (no allocation once the weights'
// buffer has grown).
// Thread-safety: pure functions; reentrant.
#pragma once

#include <span>
#include <vector>

#include <opencv2/core.hpp>

namespace fima::geometry {

// A line through edge points as cv::fitLine(DIST_HUBER, param 0) finds it, deterministically and
// in a sixth of its time or less (1-3.5 us against 21-23 us for 6-24 points): from least-squares
// starts, rounds of total least squares reweighted by the Huber function of each point's distance
// (constant 1.345 px) until the line moves less than 0.01 px and 1e-3 rad (at most 50 rounds),
// the answer the line of the smallest sum of distances seen (cv::fitLine's choice among its
// rounds). cv::fitLine starts from 20 random subsets of 10 points (all of them, up to 10); this
// starts from all the points and, beyond 10, from two thirds of them at either end and in the
// middle, one of which misses a run of points an occluder displaced at an end. As near the true
// edge as cv::fitLine's (tests/core/geometry/test_geometry.cpp, LineFit), and the detector's
// corners as near the print (test_detector_scenes.cpp). Returned as cv::fitLine does: (vx, vy,
// x0, y0), a unit direction and a point on the line. At least two distinct points; `weights` is
// scratch.
cv::Vec4f fitLineHuber(std::span<const cv::Point2f> points, std::vector<float>& weights);

} // namespace fima::geometry
