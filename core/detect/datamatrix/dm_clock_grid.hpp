// dm mode's read of a bare Data Matrix by its own finder patterns, without ZXing's detector:
// from a candidate outline, the L finder (two solid sides) and the clock tracks (two alternating
// sides) are found and the outline refitted to their edges; the module counts (square, rectangular
// and DMRE sizes) come from the clock tracks, and each column's and row's centre from the clock
// tracks' transitions (perspective left by the outline's homography, lens bending and modules of
// uneven width); every module is sampled against dark and light reference surfaces fitted to the
// finder patterns and refitted to the classified modules (uneven light, low contrast); the grid is
// decoded by ZXing in pure mode, and a damaged square symbol again after Reed-Solomon correction
// with its least certain codewords as erasures (dm_codewords.hpp), the text still ZXing's.
// Thread-safety: functions of their arguments; reentrant.
#pragma once

#include <cstddef>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"
#include "core/detect/contours.hpp"
#include "core/detect/detection.hpp"

namespace fima::detect {

// Reads the bare symbol whose outline is roughly `outline` (frame px, any corner first) in
// `gray`; nothing where no L finder and clock tracks are found there or the grid does not decode.
// The detection's `box` is the refitted outline, corner 0 the symbol's top-left (L finder at left
// and bottom); `finder_score` the share of finder and clock modules sampled as expected.
[[nodiscard]] std::optional<DataMatrixDetection> readBareByFinder(const cv::Mat& gray, const Quad& outline);

// Outlines of bare symbols that the quad filter may miss (a symbol's contour is ragged, its
// clock-track sides not straight): every blob of ink with at least three holes on the candidate
// levels (`trees[i]` traced on pyramid level `levels[i]`), as the quad of its convex hull in frame
// px, at least `min_side_px` a side; one per blob where levels repeat it. Into `out`, at most
// kMaxBareOutlines of them (the first found, finest level first): each costs a finder search, and
// a textured or hostile frame may hold hundreds of such blobs.
inline constexpr std::size_t kMaxBareOutlines = 32;
void bareSymbolOutlines(const std::vector<ContourTree>& trees, const std::vector<int>& levels, double min_side_px,
                        std::vector<Quad>& out);

} // namespace fima::detect
