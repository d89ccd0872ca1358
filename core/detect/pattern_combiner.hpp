// Stage 5 of the detector (the paper's Algorithm 1): each decoded Data Matrix of a DAH pattern is
// an anchor; its friend region and the ArUco markers whose ids satisfy the CRC mapping for that
// payload, and which lie where the layout puts them, are bound to it. A pattern needs at least
// one Data Matrix and one ArUco (every DM cell is adjacent to both ArUco cells).
// Thread-safety: a function of its arguments; the scratch is thread-bound.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/detection.hpp"

namespace fima::detect {

struct CombinerScratch;

// The patterns into `out` (its records, and their strings' capacity, reused through the scratch).
// `tolerance` is the largest distance, in cell sides, between a sub-marker's centre and where
// the anchor's homography predicts it.
void combinePatterns(const std::vector<DataMatrixDetection>& dms, const std::vector<ArucoDetection>& arucos,
                     int id_count, CombinerScratch& scratch, std::vector<PatternDetection>& out,
                     double tolerance = 0.3);

// The least-squares homography (reprojection error in `image`) taking `world` to `image`, n >= 4
// point pairs: exact for four (cv::getPerspectiveTransform), otherwise a normalised linear fit
// refined by Gauss-Newton (what cv::findHomography(method 0) computes). Identity if degenerate.
[[nodiscard]] cv::Matx33d fitHomography(const cv::Point2f* world, const cv::Point2f* image, int n);

} // namespace fima::detect
