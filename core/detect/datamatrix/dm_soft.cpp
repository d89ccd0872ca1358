#include "core/detect/datamatrix/dm_soft.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/detect/datamatrix/dm_decoder.hpp"
#include "core/detect/datamatrix/dm_sampling.hpp"
#include "core/geometry/quad.hpp"
#include "core/geometry/warp.hpp"
#include "core/marker/marker.hpp"

namespace fima::detect {
namespace {

// The sampled grid: the symbol, its two-module quiet zone and one ring of the finder box's band.
constexpr int kRing = 3;
constexpr int kSweeps = 10;
// Gauss-Newton steps of the grid's alignment at most, and the module (px) above which it is
// not tried (a corner a fraction of a pixel off does not move the grid off its modules).
constexpr int kAlignSteps = 4;
constexpr double kMaxAlignedModulePx = 5;
// The largest RMS of the known modules' samples against the fitted kernel of a symbol worth decoding.
constexpr double kMaxFitRms = 0.6;

// The 3x3 kernel at module spacing: weights by offset (dr + 1, dc + 1) and the offset a. Not
// symmetric: a grid a fraction of a module off (corners a little wrong) shifts the weights.
struct Kernel {
    double a = 0;
    std::array<std::array<double, 3>, 3> w{};
    [[nodiscard]] double sumSquares() const {
        double s = 0;
        for (const auto& row : w)
            for (const double v : row)
                s += v * v;
        return s;
    }
};

constexpr int kFeatures = 10;
using Row = std::array<double, kFeatures + 1>; // 1, the nine modules of a 3x3 neighbourhood, the sample

// Position (R, C) of the N x N grid as a row of the kernel fit.
Row fitRow(const std::vector<float>& x, const std::vector<float>& y, int big_n, int row, int col) {
    Row f{};
    f[0] = 1.0;
    std::size_t k = 1;
    for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc)
            f[k++] = x[static_cast<std::size_t>((row + dr) * big_n + col + dc)];
    f[kFeatures] = y[static_cast<std::size_t>(row * big_n + col)];
    return f;
}

double predicted(const cv::Vec<double, kFeatures>& x, const Row& f) {
    double pred = 0;
    for (int p = 0; p < kFeatures; ++p)
        pred += x[p] * f[static_cast<std::size_t>(p)];
    return pred;
}

// Least squares of `rows`, trimmed once against outliers (occluders); false if singular. `rms`:
// of every row against the trimmed fit.
bool solveKernel(const std::vector<Row>& rows, std::vector<double>& residuals, std::vector<double>& sorted, Kernel& k,
                 double& rms) {
    auto solve = [&](double cut, cv::Vec<double, kFeatures>& x) {
        cv::Matx<double, kFeatures, kFeatures> ata = cv::Matx<double, kFeatures, kFeatures>::zeros();
        cv::Vec<double, kFeatures> atb = cv::Vec<double, kFeatures>::all(0);
        int used = 0;
        for (std::size_t i = 0; i < rows.size(); ++i) {
            if (!residuals.empty() && residuals[i] > cut) continue;
            const Row& f = rows[i];
            for (int p = 0; p < kFeatures; ++p) {
                atb[p] += f[static_cast<std::size_t>(p)] * f[kFeatures];
                for (int q = p; q < kFeatures; ++q)
                    ata(p, q) += f[static_cast<std::size_t>(p)] * f[static_cast<std::size_t>(q)];
            }
            ++used;
        }
        for (int p = 0; p < kFeatures; ++p)
            for (int q = 0; q < p; ++q)
                ata(p, q) = ata(q, p);
        return used >= 4 * kFeatures && cv::solve(ata, atb, x, cv::DECOMP_CHOLESKY);
    };
    residuals.clear();
    cv::Vec<double, kFeatures> x;
    if (!solve(0, x)) return false;
    for (const Row& f : rows)
        residuals.push_back(std::abs(f[kFeatures] - predicted(x, f)));
    sorted.assign(residuals.begin(), residuals.end());
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
    const double cut = 3 * sorted[sorted.size() / 2] + 0.02;
    if (!solve(cut, x)) return false;
    double sum = 0;
    for (const Row& f : rows) {
        const double e = f[kFeatures] - predicted(x, f);
        sum += e * e;
    }
    rms = std::sqrt(sum / static_cast<double>(rows.size()));
    k.a = x[0];
    for (std::size_t i = 0; i < 9; ++i)
        k.w[i / 3][i % 3] = x[static_cast<int>(i) + 1];
    return true;
}

} // namespace

namespace {

// The sampled grid's geometry: the symbol of n modules, its quiet zone and one ring of the box's
// band (big_n = n + 2 kRing per side), module m and the first ring's edge `origin` in the box's
// unit square.
struct SoftGrid {
    int n = 0, big_n = 0, rotation = 0;
    double m = 0, origin = 0;
    [[nodiscard]] std::size_t cells() const { return static_cast<std::size_t>(big_n * big_n); }
};

SoftGrid gridOf(int size, int rotation = 0) {
    SoftGrid g;
    g.n = size;
    g.big_n = g.n + 2 * kRing;
    g.rotation = rotation;
    constexpr double band = marker::dah::kBoxThicknessUnits / marker::dah::kCellUnits;
    g.m = (1.0 - 2 * band) / (g.n + 2 * marker::dah::kDmQuietModules);
    g.origin = band + (marker::dah::kDmQuietModules - kRing) * g.m;
    return g;
}
SoftGrid gridOf(const SampledSymbol& symbol) { return gridOf(symbol.size, symbol.rotation); }

cv::Point2d mapUnit(const cv::Matx33d& h, double u, double v) {
    const double w = h(2, 0) * u + h(2, 1) * v + h(2, 2);
    return {(h(0, 0) * u + h(0, 1) * v + h(0, 2)) / w, (h(1, 0) * u + h(1, 1) * v + h(1, 2)) / w};
}

// Step 1: samples through `box`, upright, normalised (0 white, 1 black) by the box's planes; the
// unit-square position and the black-to-white span of each kept for the alignment.
void sampleGrid(const cv::Mat& image, const Quad& box, const SampledSymbol& symbol, const SoftGrid& g,
                DecodeScratch::Soft& ws) {
    const cv::Matx33d h = geometry::unitSquareTo(box);
    const auto& bp = symbol.black_plane;
    const auto& wp = symbol.white_plane;
    ws.y.resize(g.cells());
    ws.u.resize(g.cells());
    ws.v.resize(g.cells());
    ws.span.resize(g.cells());
    for (int r = 0; r < g.big_n; ++r) {
        for (int c = 0; c < g.big_n; ++c) {
            const double u = g.origin + (c + 0.5) * g.m, v = g.origin + (r + 0.5) * g.m;
            const cv::Point2d p = mapUnit(h, u, v);
            const double grey = geometry::bilinearAt(image, p.x, p.y);
            const double black = bp[0] + bp[1] * u + bp[2] * v, white = wp[0] + wp[1] * u + wp[2] * v;
            const double span = std::max(white - black, 1.0);
            const std::size_t i = sampledModuleIndex(r, c, g.big_n, g.rotation);
            ws.y[i] = static_cast<float>((white - grey) / span);
            ws.u[i] = static_cast<float>(u);
            ws.v[i] = static_cast<float>(v);
            ws.span[i] = static_cast<float>(span);
        }
    }
}

// What is known: the band ring black, the quiet zone white, the symbol's finder patterns; the
// data modules start at their clamped samples.
bool initialiseModules(const SoftGrid& g, DecodeScratch::Soft& ws) {
    const int n = g.n, big_n = g.big_n;
    const auto cw_modules = dmCodewordModules(n);
    ws.known.assign(g.cells(), 1);
    ws.x.assign(g.cells(), 0.0F);
    for (int i = 0; i < big_n; ++i) {
        for (const auto& [r, c] : {std::pair{0, i}, std::pair{big_n - 1, i}, std::pair{i, 0}, std::pair{i, big_n - 1}})
            ws.x[static_cast<std::size_t>(r * big_n + c)] = 1.0F;
    }
    ws.codewords.assign(cw_modules.size(), 0);
    if (!writeDmCodewords(ws.codewords, n, ws.grid.modules)) return false;
    for (int r = 0; r < n; ++r) {
        for (int c = 0; c < n; ++c)
            ws.x[static_cast<std::size_t>((r + kRing) * big_n + c + kRing)] =
                ws.grid.modules[static_cast<std::size_t>(r * n + c)] != 0 ? 1.0F : 0.0F;
    }
    for (const auto& bits : cw_modules) {
        for (const int mod : bits) {
            const auto i = static_cast<std::size_t>((mod / n + kRing) * big_n + mod % n + kRing);
            ws.known[i] = 0;
            ws.x[i] = std::clamp(ws.y[i], 0.0F, 1.0F);
        }
    }
    return true;
}

double weightTo(const Kernel& k, int dr, int dc) {
    return k.w[static_cast<std::size_t>(dr + 1)][static_cast<std::size_t>(dc + 1)];
}

// The kernel's prediction of the sample at (r, c) from the current module estimates.
double prediction(const Kernel& k, const DecodeScratch::Soft& ws, int big_n, int r, int c) {
    double pred = k.a;
    for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc)
            pred += weightTo(k, dr, dc) * ws.x[static_cast<std::size_t>((r + dr) * big_n + c + dc)];
    return pred;
}

// Steps 2-3 once: the kernel fitted to the known modules (with the data modules' current
// estimates as their neighbours), then the data modules equalised through it.
bool fitAndEqualise(const SoftGrid& g, DecodeScratch& scratch, Kernel& k, double& rms) {
    auto& ws = scratch.soft;
    const int n = g.n, big_n = g.big_n;
    ws.rows.clear();
    for (int r = 1; r < big_n - 1; ++r) {
        for (int c = 1; c < big_n - 1; ++c) {
            if (ws.known[static_cast<std::size_t>(r * big_n + c)] != 0)
                ws.rows.push_back(fitRow(ws.x, ws.y, big_n, r, c));
        }
    }
    if (!solveKernel(ws.rows, ws.residuals, scratch.sorted, k, rms)) return false;
    double total = 0;
    for (const auto& row : k.w)
        for (const double v : row)
            total += v;
    // The planes come from the band's middle and the quiet zone, which blur pulls towards each
    // other: the fitted gain (total) may exceed 1. No lens gives a centre weight below a tenth.
    if (total < 0.3 || total > 4 || k.w[1][1] < 0.1 * total) return false;

    // Residuals over the symbol; coordinate descent on the unknown modules, kept in [0, 1].
    ws.r.assign(g.cells(), 0.0F);
    for (int r = kRing; r < kRing + n; ++r) {
        for (int c = kRing; c < kRing + n; ++c) {
            const auto i = static_cast<std::size_t>(r * big_n + c);
            ws.r[i] = static_cast<float>(ws.y[i] - prediction(k, ws, big_n, r, c));
        }
    }
    const double hess = k.sumSquares();
    for (int sweep = 0; sweep < kSweeps; ++sweep) {
        for (int r = kRing + 1; r < kRing + n - 1; ++r) {
            for (int c = kRing + 1; c < kRing + n - 1; ++c) {
                const auto i = static_cast<std::size_t>(r * big_n + c);
                if (ws.known[i] != 0) continue;
                // Module i enters the sample at i + d with the weight of offset -d.
                double grad = 0;
                for (int dr = -1; dr <= 1; ++dr)
                    for (int dc = -1; dc <= 1; ++dc)
                        grad += weightTo(k, -dr, -dc) * ws.r[static_cast<std::size_t>((r + dr) * big_n + c + dc)];
                const float next = std::clamp(static_cast<float>(ws.x[i] + grad / hess), 0.0F, 1.0F);
                const double delta = next - ws.x[i];
                if (delta == 0) continue;
                ws.x[i] = next;
                for (int dr = -1; dr <= 1; ++dr)
                    for (int dc = -1; dc <= 1; ++dc)
                        ws.r[static_cast<std::size_t>((r + dr) * big_n + c + dc)] -=
                            static_cast<float>(weightTo(k, -dr, -dc) * delta);
            }
        }
    }
    return true;
}

// One Gauss-Newton step of the box's four corners (eight coordinates) that brings every sample
// nearer the kernel's prediction from the current estimates: the grid a corner error of half a
// pixel puts a quarter module off is put back. Trimmed against occluders, damped, at most
// 0.75 px per corner. The largest corner move, or a negative value where the step is singular.
double alignStep(const cv::Mat& image, Quad& box, const SoftGrid& g, const Kernel& k, DecodeScratch& scratch) {
    auto& ws = scratch.soft;
    const int big_n = g.big_n;
    const cv::Matx33d h = geometry::unitSquareTo(box);
    constexpr double kEps = 0.05;
    std::array<cv::Matx33d, 8> hk;
    for (std::size_t j = 0; j < 8; ++j) {
        Quad moved = box;
        (j % 2 == 0 ? moved[j / 2].x : moved[j / 2].y) += static_cast<float>(kEps);
        hk[j] = geometry::unitSquareTo(moved);
    }
    // Residuals of every sample with a whole neighbourhood (row-major over them), and their
    // trimming cut.
    ws.residuals.clear();
    for (int r = 1; r < big_n - 1; ++r)
        for (int c = 1; c < big_n - 1; ++c)
            ws.residuals.push_back(ws.y[static_cast<std::size_t>(r * big_n + c)] - prediction(k, ws, big_n, r, c));
    scratch.sorted.resize(ws.residuals.size());
    std::transform(ws.residuals.begin(), ws.residuals.end(), scratch.sorted.begin(),
                   [](double e) { return std::abs(e); });
    const auto mid = scratch.sorted.begin() + static_cast<std::ptrdiff_t>(scratch.sorted.size() / 2);
    std::nth_element(scratch.sorted.begin(), mid, scratch.sorted.end());
    const double cut = 3 * *mid + 0.02;
    cv::Matx<double, 8, 8> jtj = cv::Matx<double, 8, 8>::zeros();
    cv::Vec<double, 8> jte = cv::Vec<double, 8>::all(0);
    std::size_t row = 0;
    for (int r = 1; r < big_n - 1; ++r) {
        for (int c = 1; c < big_n - 1; ++c) {
            const auto i = static_cast<std::size_t>(r * big_n + c);
            const double e = ws.residuals[row++];
            if (std::abs(e) > cut) continue;
            const double u = ws.u[i], v = ws.v[i];
            const cv::Point2d p = mapUnit(h, u, v);
            // d(sample)/d(position): the normalised level falls as the image brightens.
            const double gx =
                (geometry::bilinearAt(image, p.x + 0.5, p.y) - geometry::bilinearAt(image, p.x - 0.5, p.y));
            const double gy =
                (geometry::bilinearAt(image, p.x, p.y + 0.5) - geometry::bilinearAt(image, p.x, p.y - 0.5));
            std::array<double, 8> jac{};
            for (std::size_t j = 0; j < 8; ++j) {
                const cv::Point2d d = (mapUnit(hk[j], u, v) - p) * (1.0 / kEps);
                jac[j] = -(gx * d.x + gy * d.y) / ws.span[i];
            }
            // The step that moves the sample to the prediction: jac . step = -e.
            for (std::size_t a = 0; a < 8; ++a) {
                jte[static_cast<int>(a)] -= jac[a] * e;
                for (std::size_t b = 0; b < 8; ++b)
                    jtj(static_cast<int>(a), static_cast<int>(b)) += jac[a] * jac[b];
            }
        }
    }
    double trace = 0;
    for (int a = 0; a < 8; ++a)
        trace += jtj(a, a);
    if (!(trace > 0)) return -1;
    for (int a = 0; a < 8; ++a)
        jtj(a, a) += 0.01 * trace / 8;
    cv::Vec<double, 8> step;
    if (!cv::solve(jtj, jte, step, cv::DECOMP_CHOLESKY)) return -1;
    double largest = 0;
    for (std::size_t j = 0; j < 4; ++j) {
        cv::Point2d d(step[static_cast<int>(2 * j)], step[static_cast<int>(2 * j + 1)]);
        const double len = std::hypot(d.x, d.y);
        if (len > 0.75) d *= 0.75 / len;
        box[j].x += static_cast<float>(d.x);
        box[j].y += static_cast<float>(d.y);
        largest = std::max(largest, std::min(len, 0.75));
    }
    return largest;
}

void copyLevels(const SoftGrid& g, const Kernel& k, double rms, const DecodeScratch::Soft& ws, SoftLevels& out) {
    out.size = g.n;
    out.rotation = g.rotation;
    out.kernel_centre = k.w[1][1];
    out.fit_rms = rms;
    out.level.resize(static_cast<std::size_t>(g.n * g.n));
    for (int r = 0; r < g.n; ++r)
        for (int c = 0; c < g.n; ++c)
            out.level[static_cast<std::size_t>(r * g.n + c)] =
                ws.x[static_cast<std::size_t>((r + kRing) * g.big_n + c + kRing)];
}

} // namespace

namespace {

// Steps 1-3 (twice) through `box`; false where the kernel cannot be fitted.
bool equaliseThrough(const cv::Mat& image, const Quad& box, const SampledSymbol& symbol, const SoftGrid& g,
                     DecodeScratch& scratch, Kernel& k, double& rms) {
    if (dmCodewordModules(g.n).empty()) return false;
    sampleGrid(image, box, symbol, g, scratch.soft);
    if (!initialiseModules(g, scratch.soft)) return false;
    // A first fit far off the known modules: no symbol of this size here; not worth a second.
    if (!fitAndEqualise(g, scratch, k, rms) || rms > 2 * kMaxFitRms) return false;
    return fitAndEqualise(g, scratch, k, rms);
}

} // namespace

bool equaliseBoxedSymbol(const cv::Mat& image, const Quad& box, const SampledSymbol& symbol, DecodeScratch& scratch,
                         SoftLevels& out) {
    const SoftGrid g = gridOf(symbol);
    Kernel k;
    double rms = 0;
    if (!equaliseThrough(image, box, symbol, g, scratch, k, rms)) return false;
    copyLevels(g, k, rms, scratch.soft, out);
    return true;
}

bool alignAndEqualise(const cv::Mat& image, const Quad& box, const SampledSymbol& symbol, DecodeScratch& scratch,
                      SoftLevels& out) {
    auto& ws = scratch.soft;
    const SoftGrid g = gridOf(symbol);
    Kernel k;
    double rms = 0;
    Quad aligned = box;
    if (!equaliseThrough(image, aligned, symbol, g, scratch, k, rms)) return false;
    for (int it = 0; it < kAlignSteps; ++it) {
        const double moved = alignStep(image, aligned, g, k, scratch);
        if (moved < 0) break;
        sampleGrid(image, aligned, symbol, g, ws);
        if (!fitAndEqualise(g, scratch, k, rms)) return false;
        if (moved < 0.03) break;
    }
    if (!fitAndEqualise(g, scratch, k, rms)) return false;
    copyLevels(g, k, rms, ws, out);
    return true;
}

const std::string& decodeSoftLevels(const SoftLevels& levels, DecodeScratch& scratch) {
    static const std::string none;
    auto& ws = scratch.soft;
    const int n = levels.size;
    const auto layout = dmSquareLayout(n);
    const auto cw_modules = dmCodewordModules(n);
    if (!layout || layout->blocks != 1 || cw_modules.empty()) return none;
    ws.grid.size = n;
    ws.grid.rotation = 0;
    ws.grid.modules.resize(levels.level.size());
    for (std::size_t i = 0; i < levels.level.size(); ++i)
        ws.grid.modules[i] = levels.level[i] > 0.5F ? 1 : 0;
    if (!readDmCodewords(ws.grid.modules, n, ws.codewords)) return none;
    // Codewords by reliability, least first: the smallest |level - 1/2| of their modules.
    ws.certainty.resize(levels.level.size());
    for (std::size_t i = 0; i < levels.level.size(); ++i)
        ws.certainty[i] = std::abs(levels.level[i] - 0.5F);
    codewordsByCertainty(ws.certainty, n, ws.order);
    if (ws.order.size() != ws.codewords.size()) return none;
    for (int e = 0; e <= layout->error_codewords - kDmSpareCodewords; e += 2) {
        ws.erasures.clear();
        for (int i = 0; i < e; ++i)
            ws.erasures.push_back(ws.order[static_cast<std::size_t>(i)].second);
        ws.work.assign(ws.codewords.begin(), ws.codewords.end());
        // Errors alone (no erasure) may use every codeword of correction, as ZXing would.
        if (!correctDmCodewords(ws.work, *layout, ws.erasures, e == 0 ? 0 : kDmSpareCodewords)) continue;
        if (!writeDmCodewords(ws.work, n, ws.grid.modules)) return none;
        const std::string& text = decodeModules(ws.grid, scratch);
        if (!text.empty()) return text;
    }
    return none;
}

const std::string& readSoftBoxedSymbol(const cv::Mat& image, const Quad& box, const DetectorOptions& options,
                                       DecodeScratch& ws, SampledSymbol& read) {
    static const std::string none;
    constexpr std::size_t kCandidates = 4;
    auto& tried = ws.soft.candidates;
    std::size_t count = 0;
    if (ws.symbol_count == 0) return none;
    SampledSymbol& probe = ws.soft.probe;
    probe.black_plane = ws.symbols[0].black_plane; // the box's
    probe.white_plane = ws.symbols[0].white_plane;
    for (const auto& sc : ws.scores) {
        if (sc.score < options.min_finder_score || count >= kCandidates) break;
        probe.size = sc.n;
        probe.rotation = sc.rot;
        probe.modules.resize(static_cast<std::size_t>(sc.n * sc.n));
        if (tried.size() <= count) tried.emplace_back();
        if (equaliseBoxedSymbol(image, box, probe, ws, tried[count])) ++count;
    }
    // Best fit first, by index: sorting the records themselves would swap their buffers between
    // slots, and a slot handed a smaller buffer than its next symbol needs would allocate in a
    // steady stream of frames.
    std::array<std::size_t, kCandidates> order{};
    for (std::size_t i = 0; i < count; ++i)
        order[i] = i;
    std::sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(count),
              [&](std::size_t a, std::size_t b) { return tried[a].fit_rms < tried[b].fit_rms; });
    const auto best = [&](std::size_t i) -> const SoftLevels& { return tried[order[i]]; };
    auto decoded = [&](const SoftLevels& levels) -> const std::string& {
        const std::string& text = decodeSoftLevels(levels, ws);
        if (text.empty()) return text;
        read = ws.symbols[0];
        read.size = levels.size;
        read.rotation = levels.rotation;
        read.modules.assign(ws.soft.grid.modules.begin(), ws.soft.grid.modules.end()); // as decoded
        return text;
    };
    // A candidate whose known modules the kernel cannot explain is no symbol of that size (in
    // the evaluation's frames every soft read fitted within 0.5; quads that are no finder box, such
    // as a whole pattern's outline, fit at 0.8 and more): neither decoded nor aligned.
    while (count > 0 && best(count - 1).fit_rms > kMaxFitRms)
        --count;
    for (std::size_t i = 0; i < count; ++i) {
        if (const std::string& text = decoded(best(i)); !text.empty()) return text;
    }
    // The two that fit best again, their grid aligned to the samples (the box's corners a little
    // off), where modules are small enough for a fraction of a pixel to matter.
    const double side = geometry::quadMeanSide(box);
    for (std::size_t i = 0; i < std::min<std::size_t>(count, 2); ++i) {
        if (gridOf(best(i).size).m * side > kMaxAlignedModulePx) continue;
        probe.size = best(i).size;
        probe.rotation = best(i).rotation;
        probe.modules.resize(static_cast<std::size_t>(probe.size * probe.size));
        if (!alignAndEqualise(image, box, probe, ws, ws.soft.aligned)) continue;
        if (const std::string& text = decoded(ws.soft.aligned); !text.empty()) return text;
    }
    return none;
}

} // namespace fima::detect
