// A boxed Data Matrix symbol as the detector samples it (its modules, upright, before ZXing), and
// the cache of what ZXing made of grids seen lately.
// Thread-safety: value types; a DmDecodeCache is thread-bound.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace fima::detect {

// The sampled modules of a Data Matrix region before ZXing: exposed for tests and for joint
// reading of the two regions.
struct SampledSymbol {
    int size = 0;     // n
    int rotation = 0; // quarter turns clockwise that make the sampled grid upright
    double finder_score = 0;
    double contrast = 0;
    std::vector<std::uint8_t> modules; // upright, row-major, 1 = black
    // The grey levels of black and of white across the box, a + b u + c v in the box's unit square
    // as it was sampled (u, v in [0, 1] from the quad's first corner): what a soft re-read
    // (dm_soft.hpp) normalises its samples with.
    std::array<double, 3> black_plane{}, white_plane{};
};

// A symbol's modules as soft levels (dm_soft.hpp): upright n x n, row-major, 0 white .. 1 black
// after equalisation.
struct SoftLevels {
    int size = 0;
    std::vector<float> level;
    int rotation = 0;         // of the sampled grid, as SampledSymbol::rotation
    double kernel_centre = 0; // fitted weight of a module on its own sample (1: no blur)
    double fit_rms = 0;       // RMS of the known modules' samples against the fitted kernel
};

// What ZXing made of module grids seen lately: the same bits give the same text, so a grid
// seen again is not handed to ZXing (which allocates on every call). Least recently used
// entries make room; an entry's buffers are reused.
class DmDecodeCache {
  public:
    static constexpr std::size_t kCapacity = 16;
    // The cached text for this grid ("" for one ZXing could not read), or nullptr.
    [[nodiscard]] const std::string* find(const SampledSymbol& symbol);
    const std::string& insert(const SampledSymbol& symbol, const std::string& text);
    [[nodiscard]] std::uint64_t hits() const { return hits_; }
    [[nodiscard]] std::uint64_t misses() const { return misses_; }

  private:
    struct Entry {
        int size = 0;
        std::vector<std::uint8_t> modules;
        std::string text;
        std::uint64_t used = 0;
    };
    std::vector<Entry> entries_;
    std::uint64_t clock_ = 0, hits_ = 0, misses_ = 0;
};

} // namespace fima::detect
