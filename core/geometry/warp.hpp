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

// Which pixels a warp computes: those whose x and y, modulo `period`, lie in [from, to) (the
// middles of a canonical image's cells, where a decoder reads them); by default every pixel.
struct WarpCells {
    int period = 1, from = 0, to = 1;
};

// cv::warpPerspective(src, dst, to_src, size, INTER_LINEAR | WARP_INVERSE_MAP, BORDER_REPLICATE)
// computed the same way (its blocks, 1/32 px fixed-point coordinates, 15-bit bilinear weights),
// into `dst` without the temporary maps OpenCV allocates per call. With `cells`, only those
// pixels, each the same as in the whole warp; the others keep what `dst` held.
void warpPerspectiveLinear(const cv::Mat& src, cv::Mat& dst, const cv::Matx33d& to_src, cv::Size size,
                           WarpCells cells = {});

} // namespace fima::geometry
