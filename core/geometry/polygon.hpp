// Polygon approximation and convex hull of integer contours, written into caller-owned buffers
// (no allocation once they have grown). Same results as cv::approxPolyDP(closed) and
// cv::convexHull(points, hull, clockwise = false, returnPoints = true), which allocate their
// working buffers on every call for contours of more than ~130 points.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <span>
#include <vector>

#include <opencv2/core.hpp>

namespace fima::geometry {

// Ramer-Douglas-Peucker simplification of a closed curve within `epsilon` px, as OpenCV does it
// (start between two approximately farthest points, then a clean-up pass over nearly straight
// vertices). `stack` is scratch.
void approxClosedPolygon(std::span<const cv::Point> curve, double epsilon, std::vector<cv::Point>& out,
                         std::vector<cv::Vec2i>& stack);

// Scratch of `convexHullOf`.
// The smallest and largest x and y of `points` (not empty).
struct PointBounds {
    int min_x = 0, max_x = 0, min_y = 0, max_y = 0;
};
[[nodiscard]] PointBounds boundsOf(std::span<const cv::Point> points);

struct HullScratch {
    std::vector<int> sorted, stack, hull;
    std::vector<int> counts, by_y; // the counting sorts'
};

// The convex hull (Sklansky's scan over the points sorted by x, as OpenCV does it), in OpenCV's
// orientation and starting point.
void convexHullOf(std::span<const cv::Point> points, std::vector<cv::Point>& out, HullScratch& scratch);

} // namespace fima::geometry
