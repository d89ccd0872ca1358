#include "core/detect/aruco/aruco_decoder.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "core/detect/aruco/aruco_dictionary.hpp"
#include "core/detect/canonical.hpp"
#include "core/geometry/quad.hpp"

namespace fima::detect {
namespace {

// The median of [first, last) (reorders it).
double median(float* first, float* last) {
    if (first == last) return 0;
    float* mid = first + (last - first) / 2;
    std::nth_element(first, mid, last);
    return *mid;
}

} // namespace

std::optional<ArucoDetection> decodeAruco(const ImagePyramid& pyramid, const Quad& quad,
                                          const DetectorOptions& options) {
    const ArucoDictionary& dict = *options.dictionary;
    const int bits = dict.bits(), cells = bits + 2;
    // One white ring cell around the marker; 8 px cells, 4x4 samples in each one's middle.
    const CanonicalGrid grid{cells + 2, 1, 8};
    std::array<float, 144> means{}; // up to 8 bits per side: 12 x 12 cells
    canonicalCellMeans(pyramid, quad, grid, cells * 4.0, means);
    std::array<float, 64> border{}, ring{}, data{};
    std::size_t n_border = 0, n_ring = 0;
    for (int r = 0; r < cells + 2; ++r) {
        for (int c = 0; c < cells + 2; ++c) {
            const float v = means[static_cast<std::size_t>(r * (cells + 2) + c)];
            const bool is_ring = r == 0 || c == 0 || r == cells + 1 || c == cells + 1;
            const bool is_border = !is_ring && (r == 1 || c == 1 || r == cells || c == cells);
            if (is_ring) {
                ring[n_ring++] = v;
            } else if (is_border) {
                border[n_border++] = v;
            } else {
                data[static_cast<std::size_t>((r - 2) * bits + (c - 2))] = v;
            }
        }
    }
    const double black = median(border.data(), border.data() + n_border);
    const double white = median(ring.data(), ring.data() + n_ring);
    const double contrast = white - black;
    if (contrast < options.min_contrast) return std::nullopt;
    const double threshold = (black + white) / 2;
    const auto border_errors =
        std::count_if(border.data(), border.data() + n_border, [&](float v) { return v > threshold; });
    if (border_errors > options.max_border_errors) return std::nullopt;
    std::uint64_t word = 0;
    double margin = 0.5;
    for (int k = 0; k < bits * bits; ++k) {
        const float v = data[static_cast<std::size_t>(k)];
        if (v > threshold) word |= std::uint64_t{1} << k;
        margin = std::min(margin, std::abs(v - threshold) / contrast);
    }
    const int correctable = std::min(options.max_hamming, (dict.minDistance() - 1) / 2);
    const auto found = dict.matchWithin(word, correctable);
    if (!found) return std::nullopt;
    const ArucoMatch& m = *found;
    ArucoDetection det;
    det.id = m.id;
    det.hamming = m.hamming;
    det.margin_bits = m.next_hamming - m.hamming;
    det.contrast = contrast;
    det.decode_margin = margin;
    // Code rotated clockwise `rotation` times is what the quad shows: its top-left is quad[rotation].
    det.corners = geometry::startingAt(quad, m.rotation);
    return det;
}

} // namespace fima::detect
