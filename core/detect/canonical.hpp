// Stage 3 of the detector: a candidate quad warped to a canonical square image, from the pyramid
// level that matches its size.
// Thread-safety: a function of its arguments; reentrant.
#pragma once

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"
#include "core/geometry/warp.hpp"

namespace fima::detect {

// A canonical view of a quad.
struct CanonicalView {
    cv::Mat image;    // side x side, CV_8UC1
    int level = 0;    // pyramid level it was sampled from
    double inset = 0; // px between the canonical border and the quad's edge
};

// Stage 3: warps `quad` (full-resolution px) to a square of `side` px whose border lies `inset`
// px outside the quad, sampling the coarsest pyramid level that still has at least
// `min_px_per_side` px across the quad. `view.image` is reused; with `cells`, only those pixels
// are sampled (geometry::WarpCells).
void warpToCanonical(const ImagePyramid& pyramid, const Quad& quad, int side, double inset, double min_px_per_side,
                     CanonicalView& view, geometry::WarpCells cells = {});

} // namespace fima::detect
