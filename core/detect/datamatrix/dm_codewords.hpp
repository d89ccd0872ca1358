// ECC200 codewords of a square Data Matrix's modules, and their Reed-Solomon correction with
// erasures: what the joint reading of a DAH pattern's two Data Matrix regions works on
// (dm_joint.hpp). The module placement is ISO/IEC 16022 Annex F's; the symbol attributes come
// from libdmtx; the Reed-Solomon decoder is Phil Karn's libfec (GF(256) with the Data Matrix
// field polynomial 0x12D, generator roots a^1 .. a^nroots), which corrects e erasures and t
// errors with 2t + e <= nroots.
// Thread-safety: reentrant (the tables are built once, thread-safely, on first use).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "core/marker/module_grid.hpp"

namespace fima::detect {

struct DmSquareLayout {
    int size = 0;            // n of the n x n symbol
    int regions = 1;         // data regions per side
    int region_size = 0;     // data modules per region side
    int data_codewords = 0;  // of the whole symbol
    int error_codewords = 0; // of the whole symbol
    int blocks = 1;          // interleaved Reed-Solomon blocks
};

// The layout of the square ECC200 size `size`, or nothing for a size that is not one.
[[nodiscard]] std::optional<DmSquareLayout> dmSquareLayout(int size);

// The codewords (data then error correction) that the modules of an upright n x n symbol
// (row-major, row 0 at the top, 1 = black, L finder at left and bottom) hold, into `out`.
// False for a size that is not a square ECC200 size or a module count that is not n x n.
bool readDmCodewords(std::span<const std::uint8_t> modules, int size, std::vector<std::uint8_t>& out);
// The same for a symbol as the generator makes it (marker::encodeDataMatrix).
bool readDmCodewords(const marker::ModuleGrid& symbol, std::vector<std::uint8_t>& out);

// Where each codeword's eight bits lie in the upright n x n symbol (module index row * n + col,
// the most significant bit first), data codewords first; empty for a size that is not one.
// Modules no codeword covers are the finder patterns' (and the fixed corner's of some sizes).
[[nodiscard]] std::span<const std::array<int, 8>> dmCodewordModules(int size);

// The codewords of the n x n symbol ordered by how certain their modules are, least first: each
// (certainty, index) scored by the least `certainty` (per module, row-major) of its eight
// modules. What erasure decoding gives Reed-Solomon first. Into `order`.
void codewordsByCertainty(std::span<const float> certainty, int size, std::vector<std::pair<float, int>>& order);

// The modules of the upright n x n symbol holding `codewords` (finder patterns included), into
// `out`; the inverse of readDmCodewords. False for a bad size or codeword count.
bool writeDmCodewords(std::span<const std::uint8_t> codewords, int size, std::vector<std::uint8_t>& out);

// Reed-Solomon correction power (codewords) that every read with erasures keeps back as a check
// against a miscorrection (the joint, soft and finder-pattern reads).
inline constexpr int kDmSpareCodewords = 2;

struct RsCorrection {
    int erasures = 0; // positions given as erasures
    int errors = 0;   // further positions corrected
};

// Corrects the codewords of a single-block symbol in place (Reed-Solomon with erasures at
// `erasures`, indices into `codewords`). Nothing where they cannot be corrected, where the size
// has more than one block, or where 2 x errors + erasures > error codewords - `spare` (the
// correction power kept back as a check against miscorrection).
[[nodiscard]] std::optional<RsCorrection> correctDmCodewords(std::vector<std::uint8_t>& codewords,
                                                             const DmSquareLayout& layout,
                                                             std::span<const int> erasures, int spare);

} // namespace fima::detect
