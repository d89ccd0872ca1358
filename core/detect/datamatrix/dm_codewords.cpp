#include "core/detect/datamatrix/dm_codewords.hpp"

#include <algorithm>
#include <array>
#include <map>
#include <memory>
#include <mutex>

#include <dmtx.h>

extern "C" {
#include <fec.h>
}

namespace fima::detect {
namespace {

// Where each bit of each codeword lies: symbol module index (row * n + col), MSB first.
struct Placement {
    DmSquareLayout layout;
    std::vector<std::array<int, 8>> bits;
    std::vector<int> fixed_black; // the unused bottom-right corner modules set black (Annex F)
};

// ISO/IEC 16022 Annex F: the placement of codeword bits in the mapping matrix (nrow x ncol, the
// symbol without its finder patterns), bit 1 the most significant.
class MappingWalk {
  public:
    MappingWalk(int nrow, int ncol) : nrow_(nrow), ncol_(ncol), owner_(static_cast<std::size_t>(nrow * ncol), 0) {}

    // Fills `bits` (mapping-matrix indices) and returns the index of the unfilled corner, if any.
    std::vector<std::array<int, 8>> run(bool& corner_unfilled) {
        int chr = 1, row = 4, col = 0;
        do {
            if (row == nrow_ && col == 0) corner(chr++, kCorner1);
            if (row == nrow_ - 2 && col == 0 && ncol_ % 4 != 0) corner(chr++, kCorner2);
            if (row == nrow_ - 2 && col == 0 && ncol_ % 8 == 4) corner(chr++, kCorner3);
            if (row == nrow_ + 4 && col == 2 && ncol_ % 8 == 0) corner(chr++, kCorner4);
            do {
                if (row < nrow_ && col >= 0 && owner_[idx(row, col)] == 0) utah(row, col, chr++);
                row -= 2;
                col += 2;
            } while (row >= 0 && col < ncol_);
            row += 1;
            col += 3;
            do {
                if (row >= 0 && col < ncol_ && owner_[idx(row, col)] == 0) utah(row, col, chr++);
                row += 2;
                col -= 2;
            } while (row < nrow_ && col >= 0);
            row += 3;
            col += 1;
        } while (row < nrow_ || col < ncol_);
        corner_unfilled = owner_[idx(nrow_ - 1, ncol_ - 1)] == 0;
        return std::move(bits_);
    }

  private:
    using CornerSpec = std::array<std::array<int, 2>, 8>; // (row, col); negative: from the far edge
    static constexpr CornerSpec kCorner1{{{-1, 0}, {-1, 1}, {-1, 2}, {0, -2}, {0, -1}, {1, -1}, {2, -1}, {3, -1}}};
    static constexpr CornerSpec kCorner2{{{-3, 0}, {-2, 0}, {-1, 0}, {0, -4}, {0, -3}, {0, -2}, {0, -1}, {1, -1}}};
    static constexpr CornerSpec kCorner3{{{-3, 0}, {-2, 0}, {-1, 0}, {0, -2}, {0, -1}, {1, -1}, {2, -1}, {3, -1}}};
    static constexpr CornerSpec kCorner4{{{-1, 0}, {-1, -1}, {0, -3}, {0, -2}, {0, -1}, {1, -3}, {1, -2}, {1, -1}}};

    [[nodiscard]] std::size_t idx(int row, int col) const { return static_cast<std::size_t>(row * ncol_ + col); }

    void module(int row, int col, int chr, int bit) {
        if (row < 0) {
            row += nrow_;
            col += 4 - ((nrow_ + 4) % 8);
        }
        if (col < 0) {
            col += ncol_;
            row += 4 - ((ncol_ + 4) % 8);
        }
        owner_[idx(row, col)] = chr;
        if (bits_.size() < static_cast<std::size_t>(chr)) bits_.resize(static_cast<std::size_t>(chr));
        bits_[static_cast<std::size_t>(chr - 1)][static_cast<std::size_t>(bit - 1)] = static_cast<int>(idx(row, col));
    }
    void utah(int row, int col, int chr) {
        module(row - 2, col - 2, chr, 1);
        module(row - 2, col - 1, chr, 2);
        module(row - 1, col - 2, chr, 3);
        module(row - 1, col - 1, chr, 4);
        module(row - 1, col, chr, 5);
        module(row, col - 2, chr, 6);
        module(row, col - 1, chr, 7);
        module(row, col, chr, 8);
    }
    void corner(int chr, const CornerSpec& spec) {
        for (int b = 0; b < 8; ++b) {
            const auto [r, c] = spec[static_cast<std::size_t>(b)];
            module(r < 0 ? nrow_ + r : r, c < 0 ? ncol_ + c : c, chr, b + 1);
        }
    }

    int nrow_, ncol_;
    std::vector<int> owner_;
    std::vector<std::array<int, 8>> bits_;
};

std::optional<int> dmtxIndexOf(int size) {
    for (int i = DmtxSymbol10x10; i <= DmtxSymbol144x144; ++i)
        if (dmtxGetSymbolAttribute(DmtxSymAttribSymbolRows, i) == size) return i;
    return std::nullopt;
}

Placement buildPlacement(const DmSquareLayout& l) {
    Placement p;
    p.layout = l;
    const int d = l.region_size, nmap = l.regions * d, n = l.size;
    // Mapping-matrix row or column -> symbol row or column (each region has a finder row or
    // column on either side).
    auto toSymbol = [d](int m) { return (m / d) * (d + 2) + 1 + m % d; };
    auto symbolIndex = [&](int mapping_index) {
        const int r = mapping_index / nmap, c = mapping_index % nmap;
        return toSymbol(r) * n + toSymbol(c);
    };
    bool corner_unfilled = false;
    auto bits = MappingWalk(nmap, nmap).run(corner_unfilled);
    p.bits.reserve(bits.size());
    for (const auto& cw : bits) {
        std::array<int, 8> s{};
        for (std::size_t b = 0; b < 8; ++b)
            s[b] = symbolIndex(cw[b]);
        p.bits.push_back(s);
    }
    if (corner_unfilled) {
        p.fixed_black.push_back(symbolIndex(nmap * nmap - 1));
        p.fixed_black.push_back(symbolIndex(nmap * nmap - nmap - 2));
    }
    return p;
}

const Placement* placementOf(int size) {
    static std::mutex mutex;
    static std::map<int, std::unique_ptr<const Placement>> cache;
    const auto layout = dmSquareLayout(size);
    if (!layout) return nullptr;
    const std::lock_guard lock(mutex);
    auto& slot = cache[size];
    if (!slot) slot = std::make_unique<const Placement>(buildPlacement(*layout));
    return slot.get();
}

// One libfec codec per (data, error) codeword count; decode_rs_char only reads it.
void* codecOf(const DmSquareLayout& l) {
    struct Free {
        void operator()(void* rs) const { free_rs_char(rs); }
    };
    static std::mutex mutex;
    static std::map<int, std::unique_ptr<void, Free>> cache;
    const std::lock_guard lock(mutex);
    auto& slot = cache[l.size];
    if (!slot) {
        const int nroots = l.error_codewords;
        const int pad = 255 - (l.data_codewords + l.error_codewords);
        slot.reset(init_rs_char(8, 0x12d, 1, 1, nroots, pad));
    }
    return slot.get();
}

} // namespace

std::optional<DmSquareLayout> dmSquareLayout(int size) {
    const auto i = dmtxIndexOf(size);
    if (!i) return std::nullopt;
    DmSquareLayout l;
    l.size = size;
    l.regions = dmtxGetSymbolAttribute(DmtxSymAttribHorizDataRegions, *i);
    l.region_size = dmtxGetSymbolAttribute(DmtxSymAttribDataRegionRows, *i);
    l.data_codewords = dmtxGetSymbolAttribute(DmtxSymAttribSymbolDataWords, *i);
    l.error_codewords = dmtxGetSymbolAttribute(DmtxSymAttribSymbolErrorWords, *i);
    l.blocks = dmtxGetSymbolAttribute(DmtxSymAttribInterleavedBlocks, *i);
    return l;
}

std::span<const std::array<int, 8>> dmCodewordModules(int size) {
    const Placement* p = placementOf(size);
    if (p == nullptr) return {};
    return p->bits;
}

void codewordsByCertainty(std::span<const float> certainty, int size, std::vector<std::pair<float, int>>& order) {
    order.clear();
    const Placement* p = placementOf(size);
    if (p == nullptr || certainty.size() != static_cast<std::size_t>(size * size)) return;
    for (std::size_t k = 0; k < p->bits.size(); ++k) {
        float least = 1;
        for (const int m : p->bits[k])
            least = std::min(least, certainty[static_cast<std::size_t>(m)]);
        order.emplace_back(least, static_cast<int>(k));
    }
    std::sort(order.begin(), order.end());
}

bool readDmCodewords(std::span<const std::uint8_t> modules, int size, std::vector<std::uint8_t>& out) {
    const Placement* p = placementOf(size);
    if (p == nullptr || modules.size() != static_cast<std::size_t>(size * size)) return false;
    out.assign(p->bits.size(), 0);
    for (std::size_t k = 0; k < p->bits.size(); ++k) {
        unsigned v = 0;
        for (const int m : p->bits[k])
            v = (v << 1U) | (modules[static_cast<std::size_t>(m)] != 0 ? 1U : 0U);
        out[k] = static_cast<std::uint8_t>(v);
    }
    return true;
}

bool readDmCodewords(const marker::ModuleGrid& symbol, std::vector<std::uint8_t>& out) {
    const int n = symbol.size();
    std::vector<std::uint8_t> modules(static_cast<std::size_t>(n) * static_cast<std::size_t>(n));
    for (int r = 0; r < n; ++r)
        for (int c = 0; c < n; ++c)
            modules[static_cast<std::size_t>(r * n + c)] = symbol.black(r, c) ? 1 : 0;
    return readDmCodewords(modules, n, out);
}

bool writeDmCodewords(std::span<const std::uint8_t> codewords, int size, std::vector<std::uint8_t>& out) {
    const Placement* p = placementOf(size);
    if (p == nullptr || codewords.size() != p->bits.size()) return false;
    const int n = size, d = p->layout.region_size;
    out.assign(static_cast<std::size_t>(n * n), 0);
    // Finder patterns of each region: solid left column and bottom row, alternating top row and
    // right column (black at the region's top-left and bottom-right corners).
    for (int ry = 0; ry < p->layout.regions; ++ry) {
        for (int rx = 0; rx < p->layout.regions; ++rx) {
            const int r0 = ry * (d + 2), c0 = rx * (d + 2), r1 = r0 + d + 1, c1 = c0 + d + 1;
            for (int k = 0; k < d + 2; ++k) {
                out[static_cast<std::size_t>((r0 + k) * n + c0)] = 1;
                out[static_cast<std::size_t>(r1 * n + c0 + k)] = 1;
                out[static_cast<std::size_t>(r0 * n + c0 + k)] = k % 2 == 0 ? 1 : 0;
                out[static_cast<std::size_t>((r0 + k) * n + c1)] = (d + 1 - k) % 2 == 0 ? 1 : 0;
            }
        }
    }
    for (std::size_t k = 0; k < p->bits.size(); ++k) {
        for (std::size_t b = 0; b < 8; ++b)
            out[static_cast<std::size_t>(p->bits[k][b])] = (codewords[k] >> (7 - b)) & 1U;
    }
    for (const int m : p->fixed_black)
        out[static_cast<std::size_t>(m)] = 1;
    return true;
}

std::optional<RsCorrection> correctDmCodewords(std::vector<std::uint8_t>& codewords, const DmSquareLayout& layout,
                                               std::span<const int> erasures, int spare) {
    const int total = layout.data_codewords + layout.error_codewords;
    if (layout.blocks != 1 || static_cast<int>(codewords.size()) != total ||
        static_cast<int>(erasures.size()) > layout.error_codewords - spare) {
        return std::nullopt;
    }
    void* rs = codecOf(layout);
    if (rs == nullptr) return std::nullopt;
    // On the stack (a single-block symbol has at most 255 codewords): the soft re-read calls this
    // for every failed box, and a frame that reads allocates nothing.
    std::array<int, 256> positions{};
    for (std::size_t i = 0; i < erasures.size(); ++i) {
        if (erasures[i] < 0 || erasures[i] >= total) return std::nullopt;
        positions[i] = erasures[i];
    }
    std::array<std::uint8_t, 256> work{};
    std::copy(codewords.begin(), codewords.end(), work.begin());
    const int corrected = decode_rs_char(rs, work.data(), positions.data(), static_cast<int>(erasures.size()));
    if (corrected < 0) return std::nullopt;
    RsCorrection c;
    c.erasures = static_cast<int>(erasures.size());
    c.errors = std::max(0, corrected - c.erasures);
    if (2 * c.errors + c.erasures > layout.error_codewords - spare) return std::nullopt;
    std::copy(work.begin(), work.begin() + total, codewords.begin());
    return c;
}

} // namespace fima::detect
