#include "core/detect/datamatrix/dm_sampling.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "core/geometry/quad.hpp"
#include "core/geometry/warp.hpp"
#include "core/marker/datamatrix_writer.hpp"
#include "core/marker/marker.hpp"

namespace fima::detect {
namespace {

// A plane a + b x + c y fitted to grey samples, trimmed once against outliers (occluders).
struct Plane {
    double a = 0, b = 0, c = 0;
    [[nodiscard]] double at(double x, double y) const { return a + b * x + c * y; }
};
Plane fitPlane(const std::vector<cv::Point3d>& samples, DecodeScratch& ws) {
    // Least squares through the normal equations, solved by Cholesky as cv::solve's
    // DECOMP_CHOLESKY does (written out: the 3x3 case costs a fifth of the call); the mean where
    // the samples do not span a plane.
    auto solve = [](const std::vector<cv::Point3d>& s) {
        double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0, syy = 0, sz = 0, sxz = 0, syz = 0;
        for (const auto& p : s) {
            n += 1;
            sx += p.x;
            sy += p.y;
            sxx += p.x * p.x;
            sxy += p.x * p.y;
            syy += p.y * p.y;
            sz += p.z;
            sxz += p.x * p.z;
            syz += p.y * p.z;
        }
        constexpr double kEps = std::numeric_limits<double>::epsilon();
        const double l00 = std::sqrt(n), l10 = n > 0 ? sx / l00 : 0, l20 = n > 0 ? sy / l00 : 0;
        const double d11 = sxx - l10 * l10;
        const double l11 = d11 >= kEps ? std::sqrt(d11) : 0;
        const double l21 = l11 > 0 ? (sxy - l20 * l10) / l11 : 0;
        const double d22 = syy - l20 * l20 - l21 * l21;
        if (n < kEps || d11 < kEps || d22 < kEps) return Plane{n > 0 ? sz / n : 0, 0, 0};
        const double l22 = std::sqrt(d22);
        const double y0 = sz / l00, y1 = (sxz - l10 * y0) / l11, y2 = (syz - l20 * y0 - l21 * y1) / l22;
        const double c = y2 / l22, b = (y1 - l21 * c) / l11, a = (y0 - l10 * b - l20 * c) / l00;
        return Plane{a, b, c};
    };
    Plane p = solve(samples);
    auto& res = ws.residuals;
    res.clear();
    for (const auto& s : samples)
        res.push_back(std::abs(s.z - p.at(s.x, s.y)));
    auto& sorted = ws.sorted;
    sorted.assign(res.begin(), res.end());
    const auto quartile = sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() * 3 / 4);
    std::nth_element(sorted.begin(), quartile, sorted.end()); // the same element a sort puts there
    const double cut = *quartile * 1.5 + 1.0;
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

} // namespace

void sampleBoxedSymbol(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                       DecodeScratch& ws) {
    ws.symbol_count = 0;
    // The canonical frame is the box's unit square (u, v in [0, 1], v down as printed); modules
    // are sampled straight through its homography from full resolution (DM modules are small).
    const cv::Mat& img = pyramid.levels.front();
    const cv::Matx33d h = geometry::unitSquareTo(box);
    auto at = [&](double u, double v) {
        const double w = h(2, 0) * u + h(2, 1) * v + h(2, 2);
        return geometry::bilinearAt(img, (h(0, 0) * u + h(0, 1) * v + h(0, 2)) / w,
                                    (h(1, 0) * u + h(1, 1) * v + h(1, 2)) / w);
    };
    const double side = geometry::quadMeanSide(box);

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
                    const std::size_t idx = sampledModuleIndex(r, c, n, rot);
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
        sym.black_plane = {pb.a, pb.b, pb.c};
        sym.white_plane = {pw.a, pw.b, pw.c};
        sym.modules.resize(grid.size());
        for (int r = 0; r < n; ++r) {
            for (int c = 0; c < n; ++c) {
                sym.modules[static_cast<std::size_t>(r * n + c)] = grid[sampledModuleIndex(r, c, n, sc.rot)];
            }
        }
    }
}

std::size_t sampledModuleIndex(int r, int c, int n, int rotation) {
    // Undoing one clockwise turn takes upright (r, c) back to (n-1-c, r); `rotation` turns in
    // closed form.
    int sr = r, sc = c;
    switch (rotation & 3) {
    case 1:
        sr = n - 1 - c, sc = r;
        break;
    case 2:
        sr = n - 1 - r, sc = n - 1 - c;
        break;
    case 3:
        sr = c, sc = n - 1 - r;
        break;
    default:
        break;
    }
    return static_cast<std::size_t>(sr * n + sc);
}

Corners orientedBox(const Quad& box, const SampledSymbol& symbol) {
    // Turning the sampled grid `rotation` times clockwise makes it upright: the upright top-left
    // corner is the quad's corner (4 - rotation) mod 4.
    return geometry::startingAt(box, (4 - symbol.rotation) % 4);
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

} // namespace fima::detect
