// Stage 4b of the detector: a boxed Data Matrix read. Its sampled modules are drawn as a clean,
// centred, upright grid and handed to ZXing-cpp in pure mode (~0.02 ms; Debian's ZXing 1.4 scans
// only the centre lines of what it is given), or read from the cache of grids seen lately.
// Thread-safety: functions of their arguments; the DecodeScratch is thread-bound.
#pragma once

#include <string>

#include "core/detect/candidates.hpp"
#include "core/detect/decode_scratch.hpp"
#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

// ZXing-cpp on a clean image of the modules (or the cache); "" when it does not decode.
[[nodiscard]] const std::string& decodeModules(const SampledSymbol& symbol, DecodeScratch& scratch);

// Stage 4b: reads the Data Matrix in a finder box into `out` (its strings reused); false if none.
[[nodiscard]] bool decodeBoxedDataMatrix(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                                         DecodeScratch& scratch, DataMatrixDetection& out);

} // namespace fima::detect
