// What the decoders (ArUco and Data Matrix) write per candidate, kept between candidates and
// frames so that decoding allocates nothing once it has grown.
// Thread-safety: thread-bound (one per Detector).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"
#include "core/detect/datamatrix/dm_symbol.hpp"

namespace fima::detect {

// Everything the decoders write per candidate, kept between candidates and frames.
struct DecodeScratch {
    std::vector<int> sizes;
    std::vector<cv::Point3d> blacks, whites, kept;
    std::vector<double> residuals, sorted;
    struct Score {
        int n;
        int rot;
        double score;
    };
    std::vector<Score> scores;
    std::vector<std::uint8_t> grid;
    std::vector<std::uint8_t> codewords; // a sampled symbol's, for the registry symbol match
    std::vector<SampledSymbol> symbols;  // the first `symbol_count` are this candidate's
    std::size_t symbol_count = 0;
    cv::Mat zxing_image;
    double registry_ms = 0; // time in the registry symbol match, summed (the detector resets it per frame)
    // Soft re-reads (dm_soft.hpp) left in this frame: the detector sets kSoftReadsPerFrame per
    // frame, so that a scene of many boxes that do not decode (a sheet of failed prints, a hostile
    // pattern) costs at most that many; -1 (a caller outside the detector): no limit.
    int soft_reads_left = -1;
    int soft_reads = 0; // soft re-reads run (the detector resets it per frame)
    std::string text;
    DmDecodeCache cache;
    // The soft re-read's (dm_soft.hpp): samples, estimates and residuals over the symbol and its
    // quiet zone, which modules are known, the kernel fit's rows, codeword order and erasures.
    struct Soft {
        std::vector<float> y, x, r, u, v, span, certainty;
        std::vector<std::uint8_t> known;
        std::vector<std::array<double, 11>> rows; // 10 features and the sample
        std::vector<double> residuals;
        std::vector<std::pair<float, int>> order;
        std::vector<std::uint8_t> codewords, work;
        std::vector<int> erasures;
        SampledSymbol grid, probe, read;
        std::vector<SoftLevels> candidates; // the sizes and orientations tried, best fit first
        SoftLevels aligned;
    } soft;
};

} // namespace fima::detect
