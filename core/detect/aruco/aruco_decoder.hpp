// Stage 4a of the detector: an ArUco candidate's canonical cells sampled and matched against the
// dictionary (Hamming distance and margin kept).
// Thread-safety: a function of its arguments; reentrant.
#pragma once

#include <optional>

#include "core/detect/candidates.hpp"
#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

// Stage 4a: reads an ArUco marker. Returns nothing if the border is not black, the contrast is
// too low, or no code lies within options.max_hamming bits.
[[nodiscard]] std::optional<ArucoDetection> decodeAruco(const ImagePyramid& pyramid, const Quad& quad,
                                                        const DetectorOptions& options);

} // namespace fima::detect
