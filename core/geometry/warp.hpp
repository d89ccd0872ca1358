// Perspective warps written into caller-owned images, the same as OpenCV's but without the
// buffers OpenCV allocates on every call: the homography of four point pairs, and the bilinear
// inverse-mapped warp.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <array>

#include <opencv2/core.hpp>

namespace fima::geometry {

// The homography taking the four points `from` to `to` (cv::getPerspectiveTransform's linear
// system and LU solution, without its allocated result).
[[nodiscard]] cv::Matx33d perspectiveTransform(const std::array<cv::Point2f, 4>& from,
                                               const std::array<cv::Point2f, 4>& to);

// cv::warpPerspective(src, dst, to_src, size, INTER_LINEAR | WARP_INVERSE_MAP, BORDER_REPLICATE)
// computed the same way (its blocks, 1/32 px fixed-point coordinates, 15-bit bilinear weights),
// into `dst` without the temporary maps OpenCV allocates per call.
void warpPerspectiveLinear(const cv::Mat& src, cv::Mat& dst, const cv::Matx33d& to_src, cv::Size size);

} // namespace fima::geometry
