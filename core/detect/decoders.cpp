#include "core/detect/decoders.hpp"

#include <ZXing/ReadBarcode.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <exception>
#include <numeric>

#include <opencv2/imgproc.hpp>

#include "core/detect/quad_geometry.hpp"
#include "core/marker/datamatrix_writer.hpp"
#include "core/marker/marker.hpp"

namespace fima::detect {
namespace {

// ZXing on an 8-bit grey image. ZXing 1.4's Data Matrix detector throws std::out_of_range on some
// sampled grids (an index past its BitMatrix in Deflate, seen on a far, noisy frame): that is no
// symbol, not a failure of the frame.
ZXing::Result readBarcode(const cv::Mat& img, const ZXing::DecodeHints& hints) {
    try {
        return ZXing::ReadBarcode({img.data, img.cols, img.rows, ZXing::ImageFormat::Lum, static_cast<int>(img.step)},
                                  hints);
    } catch (const std::exception&) { return {}; }
}

// The median of [first, last) (reorders it).
double median(float* first, float* last) {
    if (first == last) return 0;
    float* mid = first + (last - first) / 2;
    std::nth_element(first, mid, last);
    return *mid;
}

// Mean of a cell's central half in a canonical image with `px` px per cell.
float cellMean(const cv::Mat& canon, int row, int col, int px) {
    const int q = px / 4;
    const cv::Rect r(col * px + q, row * px + q, px - 2 * q, px - 2 * q);
    return static_cast<float>(cv::mean(canon(r))[0]);
}

// A plane a + b x + c y fitted to grey samples, trimmed once against outliers (occluders).
struct Plane {
    double a = 0, b = 0, c = 0;
    [[nodiscard]] double at(double x, double y) const { return a + b * x + c * y; }
};
Plane fitPlane(const std::vector<cv::Point3d>& samples, DecodeScratch& ws) {
    auto solve = [](const std::vector<cv::Point3d>& s) {
        cv::Matx33d ata = cv::Matx33d::zeros();
        cv::Vec3d atb(0, 0, 0);
        for (const auto& p : s) {
            const cv::Vec3d row(1, p.x, p.y);
            ata += row * row.t();
            atb += row * p.z;
        }
        cv::Vec3d x;
        if (!cv::solve(ata, atb, x, cv::DECOMP_CHOLESKY)) {
            double mean = 0;
            for (const auto& p : s)
                mean += p.z;
            return Plane{s.empty() ? 0 : mean / static_cast<double>(s.size()), 0, 0};
        }
        return Plane{x[0], x[1], x[2]};
    };
    Plane p = solve(samples);
    auto& res = ws.residuals;
    res.clear();
    for (const auto& s : samples)
        res.push_back(std::abs(s.z - p.at(s.x, s.y)));
    auto& sorted = ws.sorted;
    sorted.assign(res.begin(), res.end());
    std::sort(sorted.begin(), sorted.end());
    const double cut = sorted[sorted.size() * 3 / 4] * 1.5 + 1.0;
    auto& kept = ws.kept;
    kept.clear();
    for (std::size_t i = 0; i < samples.size(); ++i) {
        if (res[i] <= cut) kept.push_back(samples[i]);
    }
    return kept.size() >= 6 ? solve(kept) : p;
}

// Expected colour of a perimeter module of an upright ECC200 symbol: L finder left and bottom,
// clock track top (black from the left) and right (black from the bottom). -1: not perimeter.
int finderExpectation(int r, int c, int n) {
    if (c == 0 || r == n - 1) return 1;
    if (r == 0) return c % 2 == 0 ? 1 : 0;
    if (c == n - 1) return (n - 1 - r) % 2 == 0 ? 1 : 0;
    return -1;
}

// Index into an n x n grid sampled in the quad's frame of the upright module (r, c) when the
// sampled grid must turn `rot` quarter turns clockwise to be upright.
std::size_t sampledIndex(int r, int c, int n, int rot) {
    int sr = r, sc = c;
    for (int k = 0; k < rot; ++k) {
        // Undo one clockwise turn: upright (r, c) came from (n-1-c, r) before it.
        const int pr = n - 1 - sc, pc = sr;
        sr = pr;
        sc = pc;
    }
    return static_cast<std::size_t>(sr * n + sc);
}

Corners orient(const Quad& q, int shift) {
    Corners c;
    for (std::size_t i = 0; i < 4; ++i)
        c[i] = q[(i + static_cast<std::size_t>(shift)) % 4];
    return c;
}

} // namespace

cv::Matx33d perspectiveTransform(const std::array<cv::Point2f, 4>& from, const std::array<cv::Point2f, 4>& to) {
    // u = (h0 x + h1 y + h2) / (h6 x + h7 y + 1), v likewise with h3..h5: eight linear equations.
    cv::Matx<double, 8, 8> a = cv::Matx<double, 8, 8>::zeros();
    cv::Matx<double, 8, 1> b;
    for (int i = 0; i < 4; ++i) {
        const cv::Point2f p = from[static_cast<std::size_t>(i)], q = to[static_cast<std::size_t>(i)];
        a(i, 0) = a(i + 4, 3) = p.x;
        a(i, 1) = a(i + 4, 4) = p.y;
        a(i, 2) = a(i + 4, 5) = 1;
        a(i, 6) = -p.x * q.x; // products in float, as cv::getPerspectiveTransform forms them
        a(i, 7) = -p.y * q.x;
        a(i + 4, 6) = -p.x * q.y;
        a(i + 4, 7) = -p.y * q.y;
        b(i) = q.x;
        b(i + 4) = q.y;
    }
    cv::Matx<double, 8, 1> h;
    cv::solve(a, b, h, cv::DECOMP_LU);
    return {h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), 1.0};
}

void warpPerspectiveLinear(const cv::Mat& src, cv::Mat& dst, const cv::Matx33d& to_src, cv::Size size) {
    CV_Assert(src.type() == CV_8UC1 && !src.empty());
    dst.create(size, CV_8UC1);
    constexpr int kBits = 5, kTab = 1 << kBits; // INTER_BITS: 1/32 px
    constexpr int kBlock = 32;
    const double* m = to_src.val;
    const int w = src.cols, h = src.rows;
    // OpenCV's blocks: their origin enters the floating-point sums.
    int bh = std::min(kBlock / 2, size.height);
    const int bw = std::min(kBlock * kBlock / bh, size.width);
    bh = std::min(kBlock * kBlock / bw, size.height);
    for (int y = 0; y < size.height; y += bh) {
        for (int x = 0; x < size.width; x += bw) {
            const int rows = std::min(bh, size.height - y), cols = std::min(bw, size.width - x);
            for (int y1 = 0; y1 < rows; ++y1) {
                uchar* out = dst.ptr<uchar>(y + y1) + x;
                const double x0 = m[0] * x + m[1] * (y + y1) + m[2];
                const double yy0 = m[3] * x + m[4] * (y + y1) + m[5];
                const double w0 = m[6] * x + m[7] * (y + y1) + m[8];
                for (int x1 = 0; x1 < cols; ++x1) {
                    double wd = w0 + m[6] * x1;
                    wd = wd != 0 ? kTab / wd : 0;
                    const double fx = std::max(static_cast<double>(INT_MIN),
                                               std::min(static_cast<double>(INT_MAX), (x0 + m[0] * x1) * wd));
                    const double fy = std::max(static_cast<double>(INT_MIN),
                                               std::min(static_cast<double>(INT_MAX), (yy0 + m[3] * x1) * wd));
                    const int ix = cvRound(fx), iy = cvRound(fy);
                    const int sx = cv::saturate_cast<short>(ix >> kBits), sy = cv::saturate_cast<short>(iy >> kBits);
                    const int ax = ix & (kTab - 1), ay = iy & (kTab - 1);
                    // Bilinear weights (32 - a) * (32 - b) * 32 etc.: exact in 15 bits, summing to 2^15.
                    const int w00 = (kTab - ax) * (kTab - ay) * kTab, w01 = ax * (kTab - ay) * kTab;
                    const int w10 = (kTab - ax) * ay * kTab, w11 = ax * ay * kTab;
                    const int cx0 = std::clamp(sx, 0, w - 1), cx1 = std::clamp(sx + 1, 0, w - 1);
                    const uchar* r0 = src.ptr<uchar>(std::clamp(sy, 0, h - 1));
                    const uchar* r1 = src.ptr<uchar>(std::clamp(sy + 1, 0, h - 1));
                    const int v = r0[cx0] * w00 + r0[cx1] * w01 + r1[cx0] * w10 + r1[cx1] * w11;
                    out[x1] = cv::saturate_cast<uchar>((v + (1 << 14)) >> 15);
                }
            }
        }
    }
}

void warpToCanonical(const ImagePyramid& pyramid, const Quad& quad, int side, double inset, double min_px_per_side,
                     CanonicalView& view) {
    const double quad_side = quadMeanSide(quad);
    int level = 0;
    while (level + 1 < static_cast<int>(pyramid.levels.size()) &&
           quad_side / pyramid.scale(level + 1) >= min_px_per_side) {
        ++level;
    }
    const double s = pyramid.scale(level);
    std::array<cv::Point2f, 4> src, dst;
    const auto lo = static_cast<float>(inset - 0.5), hi = static_cast<float>(side - inset - 0.5);
    dst = {cv::Point2f(lo, lo), cv::Point2f(hi, lo), cv::Point2f(hi, hi), cv::Point2f(lo, hi)};
    for (std::size_t i = 0; i < 4; ++i) {
        src[i] = cv::Point2f(static_cast<float>((quad[i].x + 0.5) / s - 0.5),
                             static_cast<float>((quad[i].y + 0.5) / s - 0.5));
    }
    const cv::Matx33d h = perspectiveTransform(dst, src);
    view.level = level;
    view.inset = inset;
    warpPerspectiveLinear(pyramid.levels[static_cast<std::size_t>(level)], view.image, h, {side, side});
}

std::optional<ArucoDetection> decodeAruco(const ImagePyramid& pyramid, const Quad& quad, const DetectorOptions& options,
                                          DecodeScratch& scratch) {
    const ArucoDictionary& dict = *options.dictionary;
    const int bits = dict.bits(), cells = bits + 2, px = 8;
    // One white ring cell around the marker.
    CanonicalView& view = scratch.view;
    warpToCanonical(pyramid, quad, (cells + 2) * px, px, cells * 4.0, view);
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
    det.corners = orient(quad, m.rotation);
    return det;
}

void sampleBoxedSymbol(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                       DecodeScratch& ws) {
    ws.symbol_count = 0;
    // The canonical frame is the box's unit square (u, v in [0, 1], v down as printed); modules
    // are sampled straight through its homography from full resolution (DM modules are small).
    const cv::Mat& img = pyramid.levels.front();
    const std::array<cv::Point2f, 4> unit{cv::Point2f(0, 0), cv::Point2f(1, 0), cv::Point2f(1, 1), cv::Point2f(0, 1)};
    const cv::Matx33d h = perspectiveTransform(unit, box);
    auto at = [&](double u, double v) {
        const double w = h(2, 0) * u + h(2, 1) * v + h(2, 2);
        return bilinearAt(img, (h(0, 0) * u + h(0, 1) * v + h(0, 2)) / w, (h(1, 0) * u + h(1, 1) * v + h(1, 2)) / w);
    };
    const double side = quadMeanSide(box);

    constexpr double band = marker::dah::kBoxThicknessUnits / marker::dah::kCellUnits; // 1/16
    constexpr double inner = 1.0 - 2 * band;                                           // 7/8
    constexpr int quiet = marker::dah::kDmQuietModules;
    auto moduleOf = [&](int n) { return inner / (n + 2 * quiet); };
    // Sizes whose modules span at least 1.6 px.
    auto& sizes = ws.sizes;
    sizes.clear();
    for (int n : marker::squareDataMatrixSizes()) {
        if (moduleOf(n) * side < 1.6) break;
        sizes.push_back(n);
    }
    if (sizes.empty()) return;

    // Reference levels, one fit for all sizes: black in the middle of the box band, white one
    // module (of the largest size) inside it, in the quiet zone of every size.
    const double white_at = band + moduleOf(sizes.back());
    auto& blacks = ws.blacks;
    auto& whites = ws.whites;
    blacks.clear();
    whites.clear();
    for (int k = 0; k < 24; ++k) {
        const double t = (k + 0.5) / 24;
        for (const auto& [u, v] :
             {std::pair{t, band / 2}, std::pair{t, 1 - band / 2}, std::pair{band / 2, t}, std::pair{1 - band / 2, t}}) {
            blacks.emplace_back(u, v, at(u, v));
        }
        const double lo = white_at, hi = 1 - white_at, q = lo + (hi - lo) * t;
        for (const auto& [u, v] : {std::pair{q, lo}, std::pair{q, hi}, std::pair{lo, q}, std::pair{hi, q}}) {
            whites.emplace_back(u, v, at(u, v));
        }
    }
    const Plane pb = fitPlane(blacks, ws), pw = fitPlane(whites, ws);
    const double contrast = pw.at(0.5, 0.5) - pb.at(0.5, 0.5);
    if (contrast < options.min_contrast) return;
    auto threshold = [&](double u, double v) { return (pb.at(u, v) + pw.at(u, v)) / 2; };
    auto isBlack = [&](double u, double v) { return at(u, v) < threshold(u, v); };
    // A finder box has a dark band and a light ring inside it nearly all the way round (an
    // occluder may hide some): anything else is not worth sampling.
    const auto dark_band =
        std::count_if(blacks.begin(), blacks.end(), [&](const cv::Point3d& p) { return p.z < threshold(p.x, p.y); });
    const auto light_ring =
        std::count_if(whites.begin(), whites.end(), [&](const cv::Point3d& p) { return p.z > threshold(p.x, p.y); });
    if (dark_band < 0.7 * static_cast<double>(blacks.size()) || light_ring < 0.7 * static_cast<double>(whites.size()))
        return;

    // Score the perimeter (L finder and clock track) of every size in every orientation first;
    // sample the whole grid only for the best candidates.
    auto& scores = ws.scores;
    scores.clear();
    auto& grid = ws.grid;
    for (int n : sizes) {
        const double m = moduleOf(n), origin = band + quiet * m;
        grid.assign(static_cast<std::size_t>(n * n), 2); // 2: not sampled
        auto sampled = [&](int r, int c) {
            auto& g = grid[static_cast<std::size_t>(r * n + c)];
            if (g == 2) g = isBlack(origin + (c + 0.5) * m, origin + (r + 0.5) * m) ? 1 : 0;
            return g;
        };
        for (int rot = 0; rot < 4; ++rot) {
            int hits = 0, total = 0;
            for (int i = 0; i < n; ++i) {
                for (const auto& [r, c] :
                     {std::pair{0, i}, std::pair{n - 1, i}, std::pair{i, 0}, std::pair{i, n - 1}}) {
                    const int e = finderExpectation(r, c, n);
                    const std::size_t idx = sampledIndex(r, c, n, rot);
                    ++total;
                    hits += sampled(static_cast<int>(idx) / n, static_cast<int>(idx) % n) == e ? 1 : 0;
                }
            }
            scores.push_back({n, rot, static_cast<double>(hits) / total});
        }
    }
    std::sort(scores.begin(), scores.end(),
              [](const DecodeScratch::Score& a, const DecodeScratch::Score& b) { return a.score > b.score; });

    for (const auto& sc : scores) {
        if (sc.score < options.min_finder_score || ws.symbol_count >= 2) break;
        const int n = sc.n;
        const double m = moduleOf(n), origin = band + quiet * m;
        grid.resize(static_cast<std::size_t>(n * n));
        for (int r = 0; r < n; ++r) {
            for (int c = 0; c < n; ++c) {
                grid[static_cast<std::size_t>(r * n + c)] =
                    isBlack(origin + (c + 0.5) * m, origin + (r + 0.5) * m) ? 1 : 0;
            }
        }
        if (ws.symbols.size() <= ws.symbol_count) ws.symbols.emplace_back();
        SampledSymbol& sym = ws.symbols[ws.symbol_count++];
        sym.size = n;
        sym.rotation = sc.rot;
        sym.finder_score = sc.score;
        sym.contrast = contrast;
        sym.modules.resize(grid.size());
        for (int r = 0; r < n; ++r) {
            for (int c = 0; c < n; ++c) {
                sym.modules[static_cast<std::size_t>(r * n + c)] = grid[sampledIndex(r, c, n, sc.rot)];
            }
        }
    }
}

const std::string* DmDecodeCache::find(const SampledSymbol& symbol) {
    for (auto& e : entries_) {
        if (e.size == symbol.size && e.modules == symbol.modules) {
            e.used = ++clock_;
            ++hits_;
            return &e.text;
        }
    }
    ++misses_;
    return nullptr;
}

const std::string& DmDecodeCache::insert(const SampledSymbol& symbol, const std::string& text) {
    Entry* slot = nullptr;
    if (entries_.size() < kCapacity) {
        slot = &entries_.emplace_back();
    } else {
        slot = &*std::min_element(entries_.begin(), entries_.end(),
                                  [](const Entry& a, const Entry& b) { return a.used < b.used; });
    }
    slot->size = symbol.size;
    slot->modules.assign(symbol.modules.begin(), symbol.modules.end());
    slot->text.assign(text);
    slot->used = ++clock_;
    return slot->text;
}

const std::string& decodeModules(const SampledSymbol& symbol, DecodeScratch& ws) {
    if (const std::string* known = ws.cache.find(symbol)) return *known;
    const int n = symbol.size, px = 3, quiet = 2;
    const int side = (n + 2 * quiet) * px;
    // A view of a buffer that only grows (symbol sizes differ from candidate to candidate).
    if (ws.zxing_image.rows < side) ws.zxing_image.create(side, side, CV_8UC1);
    cv::Mat img = ws.zxing_image(cv::Rect(0, 0, side, side));
    img.setTo(cv::Scalar(255));
    for (int r = 0; r < n; ++r) {
        for (int c = 0; c < n; ++c) {
            if (symbol.modules[static_cast<std::size_t>(r * n + c)] != 0) {
                img(cv::Rect((c + quiet) * px, (r + quiet) * px, px, px)).setTo(0);
            }
        }
    }
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setIsPure(true);
    hints.setTryRotate(false);
    const auto result = readBarcode(img, hints);
    return ws.cache.insert(symbol, result.isValid() ? result.text() : std::string());
}

Corners orientedBox(const Quad& box, const SampledSymbol& symbol) {
    // Turning the sampled grid `rotation` times clockwise makes it upright: the upright top-left
    // corner is the quad's corner (4 - rotation) mod 4.
    return orient(box, (4 - symbol.rotation) % 4);
}

void describeBoxedSymbol(const Quad& box, const SampledSymbol& symbol, DataMatrixDetection& out) {
    out.bytes.clear();
    out.symbol_size = symbol.size;
    out.box = orientedBox(box, symbol);
    out.has_box = true;
    out.finder_score = symbol.finder_score;
    out.contrast = symbol.contrast;
    out.joint = out.registry = false;
}

bool decodeBoxedDataMatrix(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                           DecodeScratch& ws, DataMatrixDetection& out) {
    sampleBoxedSymbol(pyramid, box, options, ws);
    for (std::size_t i = 0; i < ws.symbol_count && i < 2; ++i) {
        const SampledSymbol& sym = ws.symbols[i];
        const std::string& text = decodeModules(sym, ws);
        if (text.empty()) continue;
        out.text.assign(text);
        describeBoxedSymbol(box, sym, out);
        return true;
    }
    return false;
}

namespace {

// ZXing (try harder, all rotations) on `img`; the symbol's corners mapped back through `to_frame`.
std::optional<DataMatrixDetection> zxingOn(const cv::Mat& img, const cv::Matx33d& to_frame) {
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setTryHarder(true);
    hints.setTryRotate(true);
    const auto r = readBarcode(img, hints);
    if (!r.isValid()) return std::nullopt;
    DataMatrixDetection det;
    det.text = r.text();
    det.bytes.assign(r.bytes().begin(), r.bytes().end());
    det.has_box = false;
    det.finder_score = 1;
    const auto& pos = r.position();
    const std::array<ZXing::PointI, 4> pts{pos.topLeft(), pos.topRight(), pos.bottomRight(), pos.bottomLeft()};
    for (std::size_t i = 0; i < 4; ++i) {
        const cv::Vec3d v = to_frame * cv::Vec3d(pts[i].x, pts[i].y, 1);
        det.box[i] = cv::Point2f(static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2]));
    }
    return det;
}

// Enlarges a small image (shortest side to at least `min_side` px) and pads it with white.
cv::Mat enlargeAndPad(const cv::Mat& img, int min_side, double& scale, int& pad) {
    scale = std::max(1.0, std::ceil(static_cast<double>(min_side) / std::min(img.cols, img.rows)));
    cv::Mat big;
    if (scale > 1) {
        cv::resize(img, big, {}, scale, scale, cv::INTER_LINEAR);
    } else {
        big = img;
    }
    pad = std::max(8, std::min(big.cols, big.rows) / 10);
    cv::Mat out;
    cv::copyMakeBorder(big, out, pad, pad, pad, pad, cv::BORDER_CONSTANT, cv::Scalar(255));
    return out;
}

} // namespace

namespace {

// Where a binary strip changes value.
std::vector<int> transitions(const std::vector<std::uint8_t>& strip) {
    std::vector<int> at;
    for (std::size_t i = 1; i < strip.size(); ++i) {
        if (strip[i] != strip[i - 1]) at.push_back(static_cast<int>(i));
    }
    return at;
}

// The centre of each of `n` runs between transitions `t` over a strip of `extent` px.
std::vector<int> runCentres(const std::vector<int>& t, int n, int extent) {
    std::vector<int> c;
    for (int k = 0; k < n; ++k) {
        const int a = k == 0 ? 0 : t[static_cast<std::size_t>(k - 1)];
        const int b = k == n - 1 ? extent : t[static_cast<std::size_t>(k)];
        c.push_back((a + b) / 2);
    }
    return c;
}

// The crop binarised (1 = dark) and the bounding box of its largest blob of ink in the middle
// (a bare symbol's L finder and clock tracks connect it into one blob); an empty box if none.
cv::Rect symbolBlob(const cv::Mat& crop, int margin, cv::Mat& bw) {
    cv::threshold(crop, bw, 0, 1, cv::THRESH_BINARY_INV | cv::THRESH_OTSU);
    const cv::Rect middle(margin / 2, margin / 2, crop.cols - margin, crop.rows - margin);
    cv::Mat labels, stats, centroids;
    const int blobs = cv::connectedComponentsWithStats(bw(middle), labels, stats, centroids, 8);
    int biggest = 0;
    for (int k = 1; k < blobs; ++k) {
        if (biggest == 0 || stats.at<int>(k, cv::CC_STAT_AREA) > stats.at<int>(biggest, cv::CC_STAT_AREA)) biggest = k;
    }
    if (biggest == 0) return {};
    const cv::Rect box(stats.at<int>(biggest, cv::CC_STAT_LEFT) + middle.x,
                       stats.at<int>(biggest, cv::CC_STAT_TOP) + middle.y, stats.at<int>(biggest, cv::CC_STAT_WIDTH),
                       stats.at<int>(biggest, cv::CC_STAT_HEIGHT));
    return box.width < 16 || box.height < 16 ? cv::Rect() : box;
}

double darkShare(const cv::Mat& bw, cv::Point a, cv::Point b) {
    cv::LineIterator it(bw, a, b);
    double dark = 0;
    for (int i = 0; i < it.count; ++i, ++it)
        dark += **it;
    return it.count > 0 ? dark / it.count : 0;
}

// Which two adjacent sides of the blob are solid (the L finder), as the first of them in the
// order top, right, bottom, left; -1 when no such pair is.
int solidSidePair(const cv::Mat& bw, const cv::Rect& box) {
    const int x0 = box.x + 2, y0 = box.y + 2, x1 = box.x + box.width - 3, y1 = box.y + box.height - 3;
    const std::array<bool, 4> solid{darkShare(bw, {x0, y0}, {x1, y0}) > 0.9, darkShare(bw, {x1, y0}, {x1, y1}) > 0.9,
                                    darkShare(bw, {x0, y1}, {x1, y1}) > 0.9, darkShare(bw, {x0, y0}, {x0, y1}) > 0.9};
    for (std::size_t k = 0; k < 4; ++k) {
        if (solid[k] && solid[(k + 1) % 4] && !solid[(k + 2) % 4] && !solid[(k + 3) % 4]) return static_cast<int>(k);
    }
    return -1;
}

// Reads an upright bare symbol in the middle of `crop` by its own clock tracks: the alternating
// top row and right column give every column's and row's centre, so a print whose modules are of
// uneven width is sampled right (ZXing's detector assumes a regular grid). `margin`: the crop's
// px around the candidate outline.
std::string decodeByClockTracks(const cv::Mat& crop, int margin) {
    cv::Mat bw;
    const cv::Rect blob = symbolBlob(crop, margin, bw);
    if (blob.empty()) return {};
    const int x0 = blob.x, y0 = blob.y, w = blob.width, h = blob.height;
    const int x1 = x0 + w - 1, y1 = y0 + h - 1;
    auto row = [&](int y) {
        return std::vector<std::uint8_t>(bw.ptr<std::uint8_t>(y) + x0, bw.ptr<std::uint8_t>(y) + x1 + 1);
    };
    auto col = [&](int x) {
        std::vector<std::uint8_t> v;
        for (int y = y0; y <= y1; ++y)
            v.push_back(bw.at<std::uint8_t>(y, x));
        return v;
    };
    auto share = [](const std::vector<std::uint8_t>& v) {
        return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
    };
    // Upright: the L finder is the left column and the bottom row.
    if (share(col(x0 + 2)) < 0.9 || share(row(y1 - 2)) < 0.9) return {};
    const auto top = transitions(row(y0 + 2)), right = transitions(col(x1 - 2));
    const int cols = static_cast<int>(top.size()) + 1, rows = static_cast<int>(right.size()) + 1;
    if (cols < 8 || rows < 8 || cols % 2 != 0 || rows % 2 != 0) return {};
    const auto xs = runCentres(top, cols, w), ys = runCentres(right, rows, h);
    const int px = 3, quiet = 2;
    cv::Mat img((rows + 2 * quiet) * px, (cols + 2 * quiet) * px, CV_8UC1, cv::Scalar(255));
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) {
            if (bw.at<std::uint8_t>(y0 + ys[static_cast<std::size_t>(r)], x0 + xs[static_cast<std::size_t>(c)]) != 0) {
                img(cv::Rect((c + quiet) * px, (r + quiet) * px, px, px)).setTo(0);
            }
        }
    }
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setIsPure(true);
    const auto result = readBarcode(img, hints);
    return result.isValid() ? result.text() : std::string();
}

} // namespace

std::optional<DataMatrixDetection> decodeBareDataMatrix(const ImagePyramid& pyramid, const Quad& quad) {
    const double side = quadMeanSide(quad);
    // The symbol fills the middle of the crop; a quarter of its side of margin on every side.
    const int symbol_px = std::clamp(static_cast<int>(std::lround(side)), 120, 480);
    const int margin = symbol_px / 4;
    const int canon = symbol_px + 2 * margin;
    const auto lo = static_cast<float>(margin - 0.5), hi = static_cast<float>(margin + symbol_px - 0.5);
    const std::array<cv::Point2f, 4> dst{cv::Point2f(lo, lo), cv::Point2f(hi, lo), cv::Point2f(hi, hi),
                                         cv::Point2f(lo, hi)};
    const cv::Matx33d to_frame(cv::getPerspectiveTransform(dst.data(), quad.data()));
    cv::Mat crop;
    cv::warpPerspective(pyramid.levels.front(), crop, cv::Mat(to_frame), {canon, canon},
                        cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
    if (auto d = zxingOn(crop, to_frame)) return d;
    // Not a regular grid for ZXing: read the symbol by its own clock tracks, turned upright
    // (only where the blob shows an L finder: most candidates stop here, cheaply).
    cv::Mat bw;
    const cv::Rect blob = symbolBlob(crop, margin, bw);
    const int pair = blob.empty() ? -1 : solidSidePair(bw, blob);
    if (pair < 0) return std::nullopt;
    // Sides top, right, bottom, left are quad sides 0..3; the L must become the left and bottom
    // sides, which for corners starting at quad[s] are sides s+3 and s+2.
    const int shift = (pair + 2) % 4;
    Quad turned;
    for (std::size_t i = 0; i < 4; ++i)
        turned[i] = quad[(i + static_cast<std::size_t>(shift)) % 4];
    const cv::Matx33d turned_to_frame(cv::getPerspectiveTransform(dst.data(), turned.data()));
    cv::Mat upright;
    cv::warpPerspective(pyramid.levels.front(), upright, cv::Mat(turned_to_frame), {canon, canon},
                        cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
    std::string text = decodeByClockTracks(upright, margin);
    if (!text.empty()) {
        DataMatrixDetection det;
        det.text = text;
        det.bytes = std::move(text);
        det.has_box = false;
        det.box = turned; // upright: corner 0 is the symbol's top-left
        return det;
    }
    return std::nullopt;
}

std::optional<DataMatrixDetection> decodeWholeFrameDataMatrix(const cv::Mat& gray) {
    if (auto d = zxingOn(gray, cv::Matx33d::eye())) return d;
    if (std::min(gray.cols, gray.rows) >= 240) return std::nullopt;
    double scale = 1;
    int pad = 0;
    const cv::Mat img = enlargeAndPad(gray, 240, scale, pad);
    // Padded, enlarged pixel -> frame pixel (OpenCV centres).
    const double o = (scale - 1) / (2 * scale);
    const cv::Matx33d to_frame(1 / scale, 0, -pad / scale - o, 0, 1 / scale, -pad / scale - o, 0, 0, 1);
    return zxingOn(img, to_frame);
}

} // namespace fima::detect
