// Registry symbol match (docs/detector.md, "Read paths"; ReadBy::RegistrySymbol): a finder box
// whose symbol ZXing cannot read (an occluder took more codewords than its Reed-Solomon code
// corrects, and the joint read had no partner for it) is compared, codeword by codeword, with the
// symbols that every payload of the plant's registry prints in that cell (marker registry:
// MarkerRegistry::symbolsOf). The payload whose symbol agrees with it is read.
//
// The check is on the error-correction codewords. Reed-Solomon is maximum-distance separable: two
// symbols of E error-correction codewords that differ in d of their data codewords differ in at
// least E + 1 - d of them, so a payload one character off agrees in none, and a payload that
// differs in d codewords in at most d - 1; unrelated codewords agree with a chance of 1 in 256
// each. A match needs m of the E to agree exactly, m the least for which a symbol of another
// print (or texture) passes against any of the registry's 2 x n symbols with a chance of at most
// 1e-12 per box: 2 n C(E, m) / 256^m <= 1e-12 (with 2000 payloads: 8 of a 16x16 symbol's 12, 8
// of an 18x18's 14, 9 of a 20x20's 18); and no other registered symbol may agree in half as many.
//
// Buys: a Data Matrix whose symbol kept about half its codewords still names its station,
// where neither ZXing nor the joint read could. Risks: a print whose payload is not in the
// registry is never read this way (its error-correction codewords are its own), so nothing
// beyond the chance above; costs ~30 us per failed box with a 2000-payload registry.
// Thread-safety: functions of their arguments.
#pragma once

#include <cstdint>
#include <optional>
#include <span>

#include "core/detect/dah/marker_registry.hpp"
#include "core/detect/datamatrix/dm_symbol.hpp"
#include "core/detect/decode_scratch.hpp"
#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

// The least error-correction codewords of E that must agree, against `symbols` registered symbols
// (two per payload): the least m with symbols x C(E, m) / 256^m <= 1e-12, and at least 4; E + 1
// (never) where no m <= E is enough (10x10 and 12x12 symbols).
[[nodiscard]] int minEccMatches(int error_codewords, std::size_t symbols);

struct RegistrySymbolMatch {
    std::size_t index = 0; // into MarkerRegistry::payloads()
    bool top_left = true;  // the "%" symbol (else the "&" one)
    int ecc_matches = 0;   // error-correction codewords that agree
    int ecc_codewords = 0; // of the symbol
    int runner_up = 0;     // the most any other registered symbol agrees in
};

// The registered symbol the codewords sampled from an n x n symbol (data, then error correction)
// agree with, or nothing (no registered symbol of that size, too few agreements, or another one
// close behind).
[[nodiscard]] std::optional<RegistrySymbolMatch> matchRegisteredSymbol(std::span<const std::uint8_t> sampled, int size,
                                                                       const MarkerRegistry& registry);

// The symbols sampled in `box` (scratch.symbols[0 .. symbol_count), each size and orientation)
// against the registry: the first that matches fills `out` (text = prefix + payload, box oriented,
// DataMatrixDetection::registry set). False where none matches.
[[nodiscard]] bool matchBoxAgainstRegistry(const Quad& box, const MarkerRegistry& registry, DecodeScratch& scratch,
                                           DataMatrixDetection& out);

// The Data Matrix in a finder box, as the detector reads it: decodeBoxedDataMatrix, then, where
// that reads nothing, the registry symbol match if `options` hold a registry and
// read_dm_by_registry. The sampled symbols stay in `scratch` (for the joint read).
[[nodiscard]] bool readBoxedDataMatrix(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                                       DecodeScratch& scratch, DataMatrixDetection& out);

} // namespace fima::detect
