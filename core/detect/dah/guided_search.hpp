// Stage 4c of the DAH detector: every decoded sub-marker predicts, through the layout, where the
// other cells of its pattern lie; cells not yet read are decoded there. This recovers
// sub-markers whose contours an occluder broke (the contour filter never saw them as quads).
// A decoded Data Matrix knows its pattern's orientation; a decoded ArUco may be either the
// top-right or the bottom-left marker, so both hypotheses are tried, and a Data Matrix found on
// one is kept only if its payload maps to that ArUco's id there.
// Thread-safety: thread-bound through the workspace it writes to.
#pragma once

#include <vector>

#include "core/detect/candidates.hpp"
#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

struct DetectorWorkspace;

// Adds what it decodes to `dms` and `arucos` (through the workspace's scratch and record pool).
// Anchors are the detections from `first_dm` and `first_aruco` on (a second pass after the
// merged-outline search starts where the first ended: the earlier anchors' cells were tried).
// Returns the decodes it tried (predicted cells not read yet).
int searchPredictedCells(const ImagePyramid& pyramid, const DetectorOptions& options, DetectorWorkspace& ws,
                         std::vector<DataMatrixDetection>& dms, std::vector<ArucoDetection>& arucos,
                         std::size_t first_dm = 0, std::size_t first_aruco = 0);

// Merged outlines (DetectorOptions::merged_outline_search): an occluder on the white gap between
// two cells joins their black borders into one contour, so neither is a quad of its own. Each
// candidate quad (the nested ones too) that no decoded sub-marker explains is taken as (a) a whole pattern whose four
// cells merged (its sides about equal): its four corner cells are decoded, as a Data Matrix or an
// ArUco; (b) two neighbouring cells merged (one pair of sides 1.6-2.8 times the other): the two
// cells at its ends are. Either only where the white gaps between the cells show along their
// centre lines (the middle of the cross left out), which few quads without a pattern pass. What it decodes seeds
// searchPredictedCells and binds like anything else. Returns the decodes it tried.
int searchMergedOutlines(const ImagePyramid& pyramid, const Candidates& candidates, const DetectorOptions& options,
                         DetectorWorkspace& ws, std::vector<DataMatrixDetection>& dms,
                         std::vector<ArucoDetection>& arucos);

} // namespace fima::detect
