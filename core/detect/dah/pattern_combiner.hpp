// Stage 5 of the detector: the read paths (docs/detector.md), each reported in
// PatternDetection::read_by.
// - The paper's Algorithm 1 (ReadBy::DataMatrix): each decoded Data Matrix of a DAH pattern is an
//   anchor; its friend region and the ArUco markers whose ids satisfy the CRC mapping for that
//   payload, and which lie where the layout puts them, are bound to it. A pattern needs at least
//   one Data Matrix and one ArUco (every DM cell is adjacent to both ArUco cells).
// - dmbox (ReadBy::DataMatrixBox, DetectorOptions::read_dm_box_alone): an anchor no ArUco binds to
//   is a pattern by itself (with its friend, if found), unless an ArUco decoded in one of its
//   pattern's ArUco cells carries an id the payload does not map to.
// - ids+registry (ReadBy::IdsRegistry, DetectorOptions::registry): two ArUco markers no Data Matrix
//   claimed, in the top-right and bottom-left cells of one layout (each predicts the other, and
//   their eight corners fit one layout homography), whose ordered id pair names exactly one
//   registered payload; refused where a DAH Data Matrix decoded in a Data Matrix cell of that
//   layout says otherwise.
// Thread-safety: a function of its arguments; the scratch is thread-bound.
#pragma once

#include <algorithm>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

struct CombinerScratch;

// The patterns into `out` (its records, and their strings' capacity, reused through the scratch),
// with the id count and read paths of `options`. `tolerance` is the largest distance, in cell
// sides, between a sub-marker's centre and where the anchor's homography predicts it.
void combinePatterns(const std::vector<DataMatrixDetection>& dms, const std::vector<ArucoDetection>& arucos,
                     const DetectorOptions& options, CombinerScratch& scratch, std::vector<PatternDetection>& out,
                     double tolerance = 0.3);

// The largest RMS, px, of an ids+registry read's eight corners against their layout homography,
// for ArUco markers of side `cell_px`: max(1.5 px, 3% of a cell).
[[nodiscard]] inline double idsLayoutLimitPx(double cell_px) { return std::max(1.5, 0.03 * cell_px); }

// The least-squares homography (reprojection error in `image`) taking `world` to `image`, n >= 4
// point pairs: exact for four (cv::getPerspectiveTransform), otherwise a normalised linear fit
// refined by Gauss-Newton (what cv::findHomography(method 0) computes). Identity if degenerate.
[[nodiscard]] cv::Matx33d fitHomography(const cv::Point2f* world, const cv::Point2f* image, int n);

} // namespace fima::detect
