// The homography of four point pairs, the same as OpenCV's but without the buffers OpenCV
// allocates on every call.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <array>

#include <opencv2/core.hpp>

namespace fima::geometry {

// The homography taking the four points `from` to `to` (cv::getPerspectiveTransform's linear
// system and LU solution, without its allocated result).
[[nodiscard]] cv::Matx33d perspectiveTransform(const std::array<cv::Point2f, 4>& from,
                                               const std::array<cv::Point2f, 4>& to);

// The homography taking the unit square (0,0), (1,0), (1,1), (0,1) to `quad`, in closed form
// (Heckbert's square-to-quad: no linear system to solve, a tenth of perspectiveTransform's cost);
// the same matrix as perspectiveTransform(unit square, quad) within rounding.
[[nodiscard]] cv::Matx33d unitSquareTo(const std::array<cv::Point2f, 4>& quad);

} // namespace fima::geometry
