// Stages 1 and 2 of the detector (paper §3.1.2, and the ArUco 3 idea of searching a reduced
// pyramid level): preprocessing, contours with hierarchy, and the contour filter that sorts
// quads into Data Matrix regions (nested quads around one centroid) and ArUco candidates.
// Each stage writes into caller-owned buffers (see workspace.hpp), reusing their capacity.
// Thread-safety: pure functions of their arguments; reentrant.
#pragma once

#include <array>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

// Image pyramid: level 0 is the frame, level k the 2x2 means of level k - 1 (INTER_AREA's result
// for an exact half; an odd last row or column left out), so that its pixel (x, y) covers the
// frame's pixels [x 2^k, (x + 1) 2^k) x [y 2^k, (y + 1) 2^k).
struct ImagePyramid {
    std::vector<cv::Mat> levels;
    [[nodiscard]] double scale(int level) const { return static_cast<double>(1 << level); }
};

// A quadrilateral in full-resolution px, clockwise as seen in the image, from an arbitrary corner.
using Quad = std::array<cv::Point2f, 4>;

struct DmRegion {
    Quad box;              // outer edge of the finder box
    int friend_index = -1; // the other DM region of the same pattern, if one is found
    int level = 0;         // pyramid level it was found on
    bool refined = false;  // `box` refined on the full-resolution image
};

struct ArucoCandidate {
    Quad quad;
    int level = 0;
    bool refined = false; // `quad` refined on the full-resolution image
};

struct Candidates {
    std::vector<DmRegion> dm_regions;
    std::vector<ArucoCandidate> arucos;
    // Quads dropped as concentric with a larger one (a symbol in its box, a card around a pattern
    // whose cells merged): only the merged-outline search looks at them.
    std::vector<ArucoCandidate> nested;
};

struct ContourTree;
struct ThresholdScratch;
struct FilterScratch;
struct RefineScratch;

// Builds `levels` levels (at least 1) into `pyramid`: level k+1 is the 2x2 mean of level k
// (what cv::resize's INTER_AREA gives for an exact half; cv::resize itself, which allocates,
// where a side is odd). Level 0 is a header on `gray`.
void buildPyramid(const cv::Mat& gray, int levels, ImagePyramid& pyramid);

// The pyramid levels searched for candidates: the coarsest one where `min_marker_side_px` still
// spans `min_side_at_level`, then up to `extra_levels` coarser octaves.
void candidateLevels(const DetectorOptions& options, cv::Size frame, std::vector<int>& levels);

// Adaptive threshold of one level: ink (dark) = 255. The same as cv::adaptiveThreshold(MEAN_C,
// THRESH_BINARY_INV, threshold_window, threshold_offset) (box mean with replicated borders),
// from running sums kept in `scratch`.
void binarize(const cv::Mat& level_image, const DetectorOptions& options, cv::Mat& binary, ThresholdScratch& scratch);

// The contour filter (two traversals) over the contour trees of `levels` (one tree a level):
// contours without children are dropped; convex quads of ink whose hole is a concentric quad of
// the finder box's proportions are DM regions; other convex quads are ArUco candidates. Quads
// touching the border margin, and the smaller of two overlapping quads, are dropped; friend DM
// regions (centroids 1.3-2.1 sides apart) are marked.
void filterContours(const std::vector<ContourTree>& trees, const std::vector<int>& levels, cv::Size frame,
                    const DetectorOptions& options, FilterScratch& scratch, Candidates& out);

// Refines a quad's corners on the full-resolution image: sub-pixel edge points along each side
// (dark inside, light outside) within `search_px` of each side, a robust line fit per side,
// corners where lines meet; repeated (at most three passes) while a corner moves by more than
// 1 px, so that a corner an occluder threw off by more than the search reaches the print.
// Returns `quad` unchanged where an edge cannot be measured.
[[nodiscard]] Quad refineQuad(const cv::Mat& gray, const Quad& quad, double search_px, RefineScratch& scratch);

} // namespace fima::detect
