// The modules of a boxed Data Matrix sampled on the DAH's module grid: every plausible size and
// orientation scored on its L finder and clock track, the best sampled whole (before ZXing, and
// for the joint and registry reads).
// Thread-safety: functions of their arguments; the DecodeScratch is thread-bound.
#pragma once

#include "core/detect/candidates.hpp"
#include "core/detect/datamatrix/dm_symbol.hpp"
#include "core/detect/decode_scratch.hpp"
#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

// Samples the symbol in a finder box (the DAH's proportions: band 1/16 of the side, 2 white
// modules around the symbol) for every plausible size n and orientation, into
// scratch.symbols[0 .. symbol_count) (at most 2), best first.
void sampleBoxedSymbol(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                       DecodeScratch& scratch);

// Index into an n x n grid sampled in the quad's frame of the upright module (r, c), for a grid
// that must turn `rotation` quarter turns clockwise to be upright.
[[nodiscard]] std::size_t sampledModuleIndex(int r, int c, int n, int rotation);

// The box's corners in the symbol's upright order (top-left first, L finder at left and bottom).
[[nodiscard]] Corners orientedBox(const Quad& box, const SampledSymbol& symbol);

// A boxed Data Matrix record of `symbol` sampled in `box`: everything but its text (bytes empty,
// not joint, not by registry).
void describeBoxedSymbol(const Quad& box, const SampledSymbol& symbol, DataMatrixDetection& out);

} // namespace fima::detect
