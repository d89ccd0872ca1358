// The correspondences pose estimation works on: each corner a detection found, paired with where
// the layout puts it on the printed marker (marker frame: mm, origin at the centre, x right, y up,
// z = 0; docs/dah-pattern.md §3).
// Thread-safety: pure functions; reentrant.
#pragma once

#include "core/detect/detection.hpp"
#include "core/pose/pose.hpp"

namespace fima::pose {

enum class CornerSet {
    AllFound,  // the four corners of every sub-marker found (up to 16)
    OuterOnly, // the pattern's four outer corners as the detector inferred them (the paper's choice)
};

// Corners of a DAH pattern of side `size_mm` (its outer edge, docs/dah-pattern.md §2).
[[nodiscard]] Correspondences patternCorrespondences(const detect::PatternDetection& pattern, double size_mm,
                                                     CornerSet set = CornerSet::AllFound);

// Corners of one square marker of side `side_mm` centred at the origin (a single ArUco, or a
// boxed Data Matrix by its finder box).
[[nodiscard]] Correspondences squareCorrespondences(const detect::Corners& corners, double side_mm);

} // namespace fima::pose
