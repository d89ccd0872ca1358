// Stages 3 and 4 of the detector: each candidate is warped to a canonical image, sampled from the
// pyramid level that matches its size, and decoded: ArUco bits against the dictionary (Hamming
// distance kept), Data Matrix modules sampled on the DAH's module grid and handed to ZXing-cpp
// as a clean, centred, upright grid (Debian's ZXing 1.4 scans only the centre lines of what it
// is given; pure mode on a clean grid takes ~0.02 ms).
// The decoders write into caller-owned scratch (DecodeScratch), reusing its capacity; a Data
// Matrix grid seen before is read from a small cache instead of ZXing (which allocates).
// Thread-safety: functions of their arguments; a DecodeScratch is thread-bound.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"

namespace fima::detect {

// A canonical view of a quad.
struct CanonicalView {
    cv::Mat image;    // side x side, CV_8UC1
    int level = 0;    // pyramid level it was sampled from
    double inset = 0; // px between the canonical border and the quad's edge
};

// The homography taking the four points `from` to `to` (cv::getPerspectiveTransform's linear
// system and LU solution, without its allocated result).
[[nodiscard]] cv::Matx33d perspectiveTransform(const std::array<cv::Point2f, 4>& from,
                                               const std::array<cv::Point2f, 4>& to);

// cv::warpPerspective(src, dst, to_src, size, INTER_LINEAR | WARP_INVERSE_MAP, BORDER_REPLICATE)
// computed the same way (its blocks, 1/32 px fixed-point coordinates, 15-bit bilinear weights),
// into `dst` without the temporary maps OpenCV allocates per call.
void warpPerspectiveLinear(const cv::Mat& src, cv::Mat& dst, const cv::Matx33d& to_src, cv::Size size);

// Stage 3: warps `quad` (full-resolution px) to a square of `side` px whose border lies `inset`
// px outside the quad, sampling the coarsest pyramid level that still has at least
// `min_px_per_side` px across the quad. `view.image` is reused.
void warpToCanonical(const ImagePyramid& pyramid, const Quad& quad, int side, double inset, double min_px_per_side,
                     CanonicalView& view);

// The sampled modules of a Data Matrix region before ZXing: exposed for tests and for joint
// reading of the two regions.
struct SampledSymbol {
    int size = 0;     // n
    int rotation = 0; // quarter turns clockwise that make the sampled grid upright
    double finder_score = 0;
    double contrast = 0;
    std::vector<std::uint8_t> modules; // upright, row-major, 1 = black
};

// The box's corners in the symbol's upright order (top-left first, L finder at left and bottom).
[[nodiscard]] Corners orientedBox(const Quad& box, const SampledSymbol& symbol);

// A boxed Data Matrix record of `symbol` sampled in `box`: everything but its text (bytes empty,
// not joint, not by registry).
void describeBoxedSymbol(const Quad& box, const SampledSymbol& symbol, DataMatrixDetection& out);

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

// Everything the decoders write per candidate, kept between candidates and frames.
struct DecodeScratch {
    CanonicalView view;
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
    std::string text;
    DmDecodeCache cache;
};

// Stage 4a: reads an ArUco marker. Returns nothing if the border is not black, the contrast is
// too low, or no code lies within options.max_hamming bits.
[[nodiscard]] std::optional<ArucoDetection> decodeAruco(const ImagePyramid& pyramid, const Quad& quad,
                                                        const DetectorOptions& options, DecodeScratch& scratch);

// Samples the symbol in a finder box (the DAH's proportions: band 1/16 of the side, 2 white
// modules around the symbol) for every plausible size n and orientation, into
// scratch.symbols[0 .. symbol_count) (at most 2), best first.
void sampleBoxedSymbol(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                       DecodeScratch& scratch);

// ZXing-cpp on a clean image of the modules (or the cache); "" when it does not decode.
[[nodiscard]] const std::string& decodeModules(const SampledSymbol& symbol, DecodeScratch& scratch);

// Stage 4b: reads the Data Matrix in a finder box into `out` (its strings reused); false if none.
[[nodiscard]] bool decodeBoxedDataMatrix(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                                         DecodeScratch& scratch, DataMatrixDetection& out);

// Stage 4c (dm mode): reads a bare Data Matrix in a candidate quad: the quad and a margin for
// its quiet zone are warped to a centred, axis-aligned crop, enlarged where small, and handed to
// ZXing's own detector (which scans the centre lines of what it is given).
[[nodiscard]] std::optional<DataMatrixDetection> decodeBareDataMatrix(const ImagePyramid& pyramid, const Quad& quad);

// The whole frame to ZXing, enlarged and padded with white when it is small (a symbol filling a
// tiny image has no room for ZXing's detector): the fallback of dm mode.
[[nodiscard]] std::optional<DataMatrixDetection> decodeWholeFrameDataMatrix(const cv::Mat& gray);

} // namespace fima::detect
