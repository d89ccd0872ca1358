#include "core/detect/datamatrix/dm_registry.hpp"

#include <chrono>

#include <cmath>

#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/detect/datamatrix/dm_decoder.hpp"
#include "core/detect/datamatrix/dm_sampling.hpp"
#include "core/marker/marker.hpp"

namespace fima::detect {

int minEccMatches(int error_codewords, std::size_t symbols) {
    // log10 of symbols x C(E, m) / 256^m, m from 4 up.
    const double log_symbols = std::log10(static_cast<double>(std::max<std::size_t>(symbols, 1)));
    for (int m = 4; m < error_codewords; ++m) {
        double log_choose = 0; // log10 C(E, m)
        for (int k = 1; k <= m; ++k)
            log_choose += std::log10(static_cast<double>(error_codewords - m + k) / k);
        if (log_symbols + log_choose - m * std::log10(256.0) <= -12) return m;
    }
    return error_codewords + 1; // not even all of them: too small a symbol to be matched
}

std::optional<RegistrySymbolMatch> matchRegisteredSymbol(std::span<const std::uint8_t> sampled, int size,
                                                         const MarkerRegistry& registry) {
    RegistrySymbolMatch best;
    bool found = false;
    int runner_up = 0;
    for (std::size_t i = 0; i < registry.size(); ++i) {
        const auto& s = registry.symbolsOf(i);
        if (s.size != size) continue;
        for (std::size_t k = 0; k < 2; ++k) {
            const auto& expected = s.codewords[k];
            if (expected.size() != sampled.size()) continue;
            int same = 0;
            for (auto j = static_cast<std::size_t>(s.data_codewords); j < expected.size(); ++j)
                same += expected[j] == sampled[j] ? 1 : 0;
            if (!found || same > best.ecc_matches) {
                if (found) runner_up = std::max(runner_up, best.ecc_matches);
                best = {i, k == 0, same, static_cast<int>(expected.size()) - s.data_codewords, 0};
                found = true;
            } else {
                runner_up = std::max(runner_up, same);
            }
        }
    }
    if (!found || best.ecc_matches < minEccMatches(best.ecc_codewords, 2 * registry.size()) ||
        2 * runner_up >= best.ecc_matches) {
        return std::nullopt;
    }
    best.runner_up = runner_up;
    return best;
}

bool matchBoxAgainstRegistry(const Quad& box, const MarkerRegistry& registry, DecodeScratch& scratch,
                             DataMatrixDetection& out) {
    for (std::size_t i = 0; i < scratch.symbol_count; ++i) {
        const SampledSymbol& sym = scratch.symbols[i];
        if (!readDmCodewords(sym.modules, sym.size, scratch.codewords)) continue;
        const auto m = matchRegisteredSymbol(scratch.codewords, sym.size, registry);
        if (!m) continue;
        out.text.assign(1, m->top_left ? marker::dah::kTopLeftPrefix : marker::dah::kBottomRightPrefix);
        out.text += registry.payloads()[m->index];
        describeBoxedSymbol(box, sym, out);
        out.registry = true;
        return true;
    }
    return false;
}

bool readBoxedDataMatrix(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                         DecodeScratch& scratch, DataMatrixDetection& out) {
    if (decodeBoxedDataMatrix(pyramid, box, options, scratch, out)) return true;
    if (!options.read_dm_by_registry || !options.registry || scratch.symbol_count == 0) return false;
    const auto start = std::chrono::steady_clock::now();
    const bool read = matchBoxAgainstRegistry(box, *options.registry, scratch, out);
    scratch.registry_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return read;
}

} // namespace fima::detect
