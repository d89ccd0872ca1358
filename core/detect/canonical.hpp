// Stage 3 of the detector: a candidate quad seen as a canonical square grid of cells, sampled from
// the pyramid level that matches its size.
// Thread-safety: a function of its arguments; reentrant.
#pragma once

#include <span>

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"

namespace fima::detect {

// The canonical square: `grid` x `grid` cells of `px` px, the quad's edges `ring` cells inside
// its border (a ring of cells around the quad, for the quiet zone).
struct CanonicalGrid {
    int grid = 10;
    int ring = 1;
    int px = 8;
};

// Stage 3: the mean grey level of each cell's central half (the pixels from px/4 to px - px/4 of
// the cell on both axes), row-major into `means` (grid * grid values), in the canonical image
// cv::warpPerspective would make of `quad` (full-resolution px) from the coarsest pyramid level
// that still has at least `min_px_per_side` px across the quad. Only those pixels are sampled,
// bilinearly in floating point (no image is made). Returns the level sampled.
int canonicalCellMeans(const ImagePyramid& pyramid, const Quad& quad, CanonicalGrid grid, double min_px_per_side,
                       std::span<float> means);

} // namespace fima::detect
