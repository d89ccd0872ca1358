#include "core/detect/aruco/aruco_decoder.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "core/detect/aruco/aruco_dictionary.hpp"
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

// Mean of a cell's central half in a canonical image with `px` px per cell (cv::mean's value:
// the sum over the count, in double).
float cellMean(const cv::Mat& canon, int row, int col, int px) {
    const int q = px / 4;
    int sum = 0;
    for (int y = row * px + q; y < (row + 1) * px - q; ++y) {
        const uchar* p = canon.ptr<uchar>(y);
        for (int x = col * px + q; x < (col + 1) * px - q; ++x)
            sum += p[x];
    }
    return static_cast<float>(static_cast<double>(sum) / ((px - 2 * q) * (px - 2 * q)));
}

} // namespace

std::optional<ArucoDetection> decodeAruco(const ImagePyramid& pyramid, const Quad& quad, const DetectorOptions& options,
                                          DecodeScratch& scratch) {
    const ArucoDictionary& dict = *options.dictionary;
    const int bits = dict.bits(), cells = bits + 2, px = 8;
    // One white ring cell around the marker.
    CanonicalView& view = scratch.view;
    // Only the cells' central halves, which cellMean reads, are sampled.
    warpToCanonical(pyramid, quad, (cells + 2) * px, px, cells * 4.0, view, {px, px / 4, px - px / 4});
    std::array<float, 64> border{}, ring{}, data{};
    std::size_t n_border = 0, n_ring = 0;
    for (int r = 0; r < cells + 2; ++r) {
        for (int c = 0; c < cells + 2; ++c) {
            const float v = cellMean(view.image, r, c, px);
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
    const ArucoMatch m = dict.match(word);
    const int correctable = std::min(options.max_hamming, (dict.minDistance() - 1) / 2);
    if (m.id < 0 || m.hamming > correctable) return std::nullopt;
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
