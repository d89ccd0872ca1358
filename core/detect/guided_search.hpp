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
// Returns the decodes it tried (predicted cells not read yet).
int searchPredictedCells(const ImagePyramid& pyramid, const DetectorOptions& options, DetectorWorkspace& ws,
                         std::vector<DataMatrixDetection>& dms, std::vector<ArucoDetection>& arucos);

} // namespace fima::detect
