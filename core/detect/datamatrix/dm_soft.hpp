// The soft re-read of a boxed Data Matrix whose hard-sampled grid did not decode (docs/detector.md,
// "Read paths"): far and blurred symbols, whose modules of ~2 px the lens smears into their
// neighbours, and symbols an occluder damaged.
//   1. Grey levels at every module centre of the symbol, of its two-module quiet zone and of one
//      ring of the finder box's band, normalised by the box's black and white planes (0 white,
//      1 black).
//   2. The blur, measured on the symbol itself: a 3x3 kernel at module spacing and an offset
//      (ten weights: a grid a fraction of a module off makes it lopsided) fitted by least squares
//      to the samples of the modules whose colour is known (the band, the quiet zone, the L finder
//      and the clock track), with the data modules' current estimates as their neighbours,
//      trimmed once against occluders.
//   3. Equalisation: the data modules' levels in [0, 1] that best explain every sample through that
//      kernel (projected coordinate descent on the least squares), undoing the smear that a
//      threshold at module centres cannot. Steps 2-3 twice.
//   4. Decoding: the codewords of the equalised grid through Reed-Solomon (libfec), errors only,
//      then with the least reliable codewords (the smallest |level - 1/2| of their eight
//      modules) as erasures, 2, 4, ... of them, always keeping two codewords of correction power
//      spare against a miscorrection; a correction's grid is decoded by ZXing (pure mode).
//   5. Where nothing decodes: the grid aligned to its samples (Gauss-Newton on the box's four
//      corners against the kernel's prediction, at most four steps: a corner half a pixel off puts
//      the grid a quarter module off), then steps 2-4 again.
// The sizes and orientations tried are those the sampler's perimeter score ranked best (at most
// four at min_finder_score or more; under heavy blur the hard clock-track samples rank the true
// size badly), in the order of their kernel's fit to the known modules; step 5 for the two best.
// Buys: symbols past the hard sampler's range (modules ~2 px under defocus of ~1 px and more), and
// symbols with more damaged codewords than errors-only decoding corrects. Costs: nothing where a
// symbol decodes hard; otherwise ~0.1-0.5 ms per failed finder box. Risks: a miscorrection within
// the radius left after the two spare codewords (its text must still decode through ZXing, and a
// DAH symbol must still carry its prefix and bind by the pattern's rules).
// Thread-safety: functions of their arguments; the DecodeScratch is thread-bound.
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"
#include "core/detect/datamatrix/dm_symbol.hpp"
#include "core/detect/decode_scratch.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

// Boxes a frame may re-read softly (DecodeScratch::soft_reads_left): a docking view holds one
// pattern, two finder boxes; the rest is room for a second print and for boxes the guided search
// predicts. At ~0.1-0.5 ms each, at most ~4 ms a frame.
inline constexpr int kSoftReadsPerFrame = 8;

// Steps 1-3: the equalised levels of `symbol` (sampled in `box` of `image`, full resolution; its
// size, rotation and the box's planes are used), into `out`; false where the kernel cannot be
// fitted (too few known modules, or a kernel no lens makes).
bool equaliseBoxedSymbol(const cv::Mat& image, const Quad& box, const SampledSymbol& symbol, DecodeScratch& ws,
                         SoftLevels& out);

// Steps 1-3 with the grid aligned to the samples first: Gauss-Newton on the box's four corners
// (a corner half a pixel off puts the grid a quarter module off, where modules are ~2 px).
bool alignAndEqualise(const cv::Mat& image, const Quad& box, const SampledSymbol& symbol, DecodeScratch& ws,
                      SoftLevels& out);

// Step 4 on levels: the decoded text, or "" where no attempt decodes.
[[nodiscard]] const std::string& decodeSoftLevels(const SoftLevels& levels, DecodeScratch& ws);

// Steps 1-4 after sampleBoxedSymbol found no symbol that decodes: the sizes and orientations its
// perimeter scores ranked best (up to four at `min_finder_score` or more: under heavy blur the
// clock track's hard samples rank the true size badly) are equalised, and decoded in the order
// of their fit to the known modules. The text (or ""), and in `read` the size and rotation it
// came from.
[[nodiscard]] const std::string& readSoftBoxedSymbol(const cv::Mat& image, const Quad& box,
                                                     const DetectorOptions& options, DecodeScratch& ws,
                                                     SampledSymbol& read);

} // namespace fima::detect
