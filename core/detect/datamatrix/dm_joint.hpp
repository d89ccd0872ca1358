// Joint reading of a DAH pattern's two Data Matrix regions (docs/detector.md, "Read paths"): the
// top-left symbol holds "%" + payload and the bottom-right one "&" + payload, at the same size
// and, but for the prefix, the same data codewords. Where neither decodes alone (an occluder on
// each), the two are read together:
//   1. both symbols' codewords (ISO 16022 placement, dm_codewords.hpp);
//   2. the data codewords where the two disagree are erasures: at least one of the two is wrong
//      there, and the prefix's own codewords are among them; where they agree, both are taken
//      as right;
//   3. each symbol's codewords, with those erasures, through Reed-Solomon (libfec), keeping two
//      codewords of correction power spare; the corrected symbol's text through ZXing must be the
//      prefix and a valid payload;
//   4. the check: the other symbol, encoded afresh with its own prefix and that payload, must
//      agree with what was sampled of it in at least a quarter of its error correction codewords
//      (random modules agree in 1 of 256; a payload one character off, in about as few).
// Buys: patterns whose two symbols each lose more codewords than their Reed-Solomon corrects,
// but not at the same places. Risks: a miscorrection inside the reduced radius that also passes
// the check on the other symbol and is a valid payload (not seen in tests/core/detect/datamatrix/test_dm_joint.cpp).
// Thread-safety: thread-bound through the scratch.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/detect/datamatrix/dm_symbol.hpp"
#include "core/detect/decode_scratch.hpp"

namespace fima::detect {

struct JointDmRead {
    std::string payload;       // without prefix
    bool from_top_left = true; // which symbol's Reed-Solomon gave it
    int erasures = 0, errors = 0;
};

// The payload the sampled top-left and bottom-right symbols of one pattern carry together, or
// nothing (sizes differ, a size with several Reed-Solomon blocks, too many disagreements, no
// correction, or the check fails).
[[nodiscard]] std::optional<JointDmRead> readDataMatrixPair(const SampledSymbol& top_left,
                                                            const SampledSymbol& bottom_right, DecodeScratch& ws);

// A finder box whose symbol did not decode alone, with what was sampled of it (the best sizes
// and orientations, at most two).
struct FailedBox {
    Quad box;
    std::array<SampledSymbol, 2> symbols;
    std::size_t symbol_count = 0;
};

// Every two failed boxes where one layout puts the top-left and the bottom-right cell (same
// orientation, the second within 12% of a cell side of where the first predicts it), read
// together: each pair read appends its two symbols to `out` (joint = true, box oriented).
void readFailedBoxPairs(const std::vector<FailedBox>& boxes, std::size_t count, DecodeScratch& ws,
                        std::vector<DataMatrixDetection>& out);

} // namespace fima::detect
