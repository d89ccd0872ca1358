#include "core/detect/datamatrix/dm_clock_grid.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/detect/datamatrix/zxing_read.hpp"
#include "core/geometry/quad.hpp"

namespace fima::detect {
namespace {

// ECC200 sizes as (rows, cols): square, rectangular, and DMRE (ISO 21471), which ZXing 1.4 reads.
constexpr std::array<std::pair<int, int>, 48> kSizes{{
    {10, 10},   {12, 12},   {14, 14},   {16, 16},   {18, 18}, {20, 20}, {22, 22}, {24, 24}, {26, 26}, {32, 32},
    {36, 36},   {40, 40},   {44, 44},   {48, 48},   {52, 52}, {64, 64}, {72, 72}, {80, 80}, {88, 88}, {96, 96},
    {104, 104}, {120, 120}, {132, 132}, {144, 144}, {8, 18},  {8, 32},  {12, 26}, {12, 36}, {16, 36}, {16, 48},
    {8, 48},    {8, 64},    {8, 80},    {8, 96},    {8, 120}, {8, 144}, {12, 64}, {12, 88}, {16, 64}, {20, 36},
    {20, 44},   {20, 64},   {22, 48},   {24, 48},   {24, 64}, {26, 40}, {26, 48}, {26, 64},
}};

// The crop: the outline mapped to a square of kSide-ish px with a margin for the quiet zone.
struct Crop {
    cv::Mat grey; // CV_8UC1
    cv::Matx33d to_frame;
    int margin = 0;
    int side = 0; // the symbol spans [margin - 0.5, margin + side - 0.5] on both axes
};

Crop warpCrop(const cv::Mat& gray, const Quad& q, int side) {
    Crop c;
    c.side = side;
    c.margin = std::max(12, side / 6);
    const auto lo = static_cast<float>(c.margin - 0.5), hi = static_cast<float>(c.margin + side - 0.5);
    const std::array<cv::Point2f, 4> dst{cv::Point2f(lo, lo), cv::Point2f(hi, lo), cv::Point2f(hi, hi),
                                         cv::Point2f(lo, hi)};
    c.to_frame = cv::Matx33d(cv::getPerspectiveTransform(dst.data(), q.data()));
    const int canon = side + 2 * c.margin;
    cv::warpPerspective(gray, c.grey, cv::Mat(c.to_frame), {canon, canon}, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                        cv::BORDER_REPLICATE);
    return c;
}

cv::Point2f toFrame(const cv::Matx33d& h, double x, double y) {
    const cv::Vec3d v = h * cv::Vec3d(x, y, 1);
    return {static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2])};
}

// Where crop point (t along side k, depth d inward from the side's nominal edge) lies; sides 0..3
// are top, right, bottom, left.
cv::Point2d sidePoint(const Crop& c, int k, double t, double d) {
    const double lo = c.margin - 0.5, hi = c.margin + c.side - 0.5;
    switch (k) {
    case 0:
        return {t, lo + d};
    case 1:
        return {hi - d, t};
    case 2:
        return {t, hi - d};
    default:
        return {lo + d, t};
    }
}

// The edge of one side: depth = a + b * t (crop px), and the share of profiles that lie on it.
struct SideFit {
    double a = 0, b = 0, on_line = 0;
    bool ok = false;
};

// Profiles across side k of the binarised crop (1 = dark), from outside inwards: the depth of the
// first dark pixel pair; a line fitted to the outermost of them (a solid side: nearly all lie on
// it; a clock track: only its dark modules do).
SideFit fitSide(const Crop& c, const cv::Mat& dark, int k) {
    constexpr int kProfiles = 48;
    const double tol = std::max(1.5, c.side / 200.0);
    std::vector<double> ts, ds;
    for (int i = 0; i < kProfiles; ++i) {
        const double t = c.margin + (0.04 + 0.92 * (i + 0.5) / kProfiles) * c.side;
        int prev = 0;
        for (int j = -c.margin / 2; j < c.side / 3; ++j) {
            const cv::Point2d p = sidePoint(c, k, t, j + 0.5);
            const int x = static_cast<int>(std::lround(p.x)), y = static_cast<int>(std::lround(p.y));
            const int v = x >= 0 && y >= 0 && x < dark.cols && y < dark.rows ? dark.at<std::uint8_t>(y, x) : 0;
            if (v != 0 && prev != 0) {
                ts.push_back(t);
                ds.push_back(j - 1);
                break;
            }
            prev = v;
        }
    }
    SideFit f;
    if (ts.size() < kProfiles / 4) return f;
    std::vector<double> sorted = ds;
    std::sort(sorted.begin(), sorted.end());
    const double start = sorted[sorted.size() * 2 / 5];
    std::vector<char> in(ds.size());
    for (std::size_t i = 0; i < ds.size(); ++i)
        in[i] = ds[i] <= start ? 1 : 0;
    for (int iter = 0; iter < 4; ++iter) {
        double n = 0, st = 0, sd = 0, stt = 0, std_ = 0;
        for (std::size_t i = 0; i < ds.size(); ++i) {
            if (in[i] == 0) continue;
            n += 1;
            st += ts[i];
            sd += ds[i];
            stt += ts[i] * ts[i];
            std_ += ts[i] * ds[i];
        }
        if (n < 4) return f;
        const double den = n * stt - st * st;
        f.b = std::abs(den) > 1e-9 ? (n * std_ - st * sd) / den : 0;
        f.a = (sd - f.b * st) / n;
        for (std::size_t i = 0; i < ds.size(); ++i)
            in[i] = std::abs(ds[i] - (f.a + f.b * ts[i])) <= tol ? 1 : 0;
    }
    f.on_line = static_cast<double>(std::accumulate(in.begin(), in.end(), 0)) / kProfiles;
    f.ok = std::abs(f.b) < 0.4;
    return f;
}

// The crop's four corners from the four fitted sides: top y = P0 + Q0 x, right x = R1 + T1 y,
// bottom y = P2 + Q2 x, left x = R3 + T3 y.
Quad cornersOf(const Crop& c, const std::array<SideFit, 4>& s) {
    const double lo = c.margin - 0.5, hi = c.margin + c.side - 0.5;
    const double p0 = lo + s[0].a, q0 = s[0].b, r1 = hi - s[1].a, t1 = -s[1].b;
    const double p2 = hi - s[2].a, q2 = -s[2].b, r3 = lo + s[3].a, t3 = s[3].b;
    auto meet = [](double p, double q, double r, double t) {
        const double x = (r + t * p) / (1 - t * q);
        return cv::Point2f(static_cast<float>(x), static_cast<float>(p + q * x));
    };
    return {meet(p0, q0, r3, t3), meet(p0, q0, r1, t1), meet(p2, q2, r1, t1), meet(p2, q2, r3, t3)};
}

// A float image sampled bilinearly, clamped.
float at(const cv::Mat& f, double x, double y) { return geometry::bilinearAt<float>(f, x, y); }

// Module centres along a clock track from its grey profile `p` (one value per crop px from the
// symbol's edge `lo`, over `extent` px), `n` modules of which the first is dark: the dark runs
// under a local threshold (halfway between the running minimum and maximum over three modules)
// give the dark modules' centres, the light ones lie between them; the last (light) module ends
// at the far edge. Empty unless exactly n / 2 dark runs are found.
std::vector<double> clockCentres(const std::vector<float>& p, double lo, int n) {
    const int extent = static_cast<int>(p.size());
    const double w = static_cast<double>(extent) / n;
    const int half = std::max(2, static_cast<int>(std::lround(1.5 * w)));
    std::vector<std::pair<double, double>> runs;
    int start = -1;
    for (int x = 0; x <= extent; ++x) {
        bool is_dark = false;
        if (x < extent) {
            float mn = p[static_cast<std::size_t>(x)], mx = mn;
            for (int k = std::max(0, x - half); k <= std::min(extent - 1, x + half); ++k) {
                mn = std::min(mn, p[static_cast<std::size_t>(k)]);
                mx = std::max(mx, p[static_cast<std::size_t>(k)]);
            }
            is_dark = p[static_cast<std::size_t>(x)] < 0.5F * (mn + mx);
        }
        if (is_dark && start < 0) start = x;
        if (!is_dark && start >= 0) {
            if (!runs.empty() && start - runs.back().second < 0.2 * w) {
                runs.back().second = x; // a light gap too short to be a module: noise
            } else {
                runs.emplace_back(start, x);
            }
            start = -1;
        }
    }
    std::erase_if(runs, [&](const auto& r) { return r.second - r.first < 0.2 * w; });
    if (static_cast<int>(runs.size()) != n / 2) return {};
    if (runs.front().first > 0.6 * w || runs.back().second > extent - 0.4 * w) return {};
    std::vector<double> c(static_cast<std::size_t>(n));
    for (int k = 0; k < n / 2; ++k) {
        const auto& r = runs[static_cast<std::size_t>(k)];
        c[static_cast<std::size_t>(2 * k)] = lo + 0.5 * (r.first + r.second);
        const double next = k + 1 < n / 2 ? runs[static_cast<std::size_t>(k + 1)].first : extent;
        c[static_cast<std::size_t>(2 * k + 1)] = lo + 0.5 * (r.second + next);
    }
    // Each module's width within reason of the mean.
    for (int k = 1; k < n; ++k) {
        const double d = c[static_cast<std::size_t>(k)] - c[static_cast<std::size_t>(k - 1)];
        if (d < 0.35 * w || d > 1.9 * w) return {};
    }
    return c;
}

// Share of a clock track's module values at `centres` that alternate as expected (dark at even
// indices from `dark_first`): each against the mean of its two neighbours.
double alternation(const std::vector<float>& v) {
    int ok = 0, total = 0;
    for (std::size_t k = 1; k + 1 < v.size(); ++k) {
        const bool dark_expected = k % 2 == 0;
        const bool darker = v[k] < 0.5F * (v[k - 1] + v[k + 1]);
        ok += darker == dark_expected ? 1 : 0;
        ++total;
    }
    return total > 0 ? static_cast<double>(ok) / total : 0;
}

struct Grid {
    int rows = 0, cols = 0;
    std::vector<double> xs, ys; // column and row centres (upright crop px)
    double score = 0;
};

// The module counts and centres of the upright crop `f` (float, L finder at left and bottom):
// the size whose clock tracks show exactly their count of dark modules and alternate best.
Grid fitGrid(const Crop& c, const cv::Mat& f) {
    const double lo = c.margin - 0.5, hi = c.margin + c.side - 0.5;
    Grid best;
    std::vector<float> top(static_cast<std::size_t>(c.side)), right(static_cast<std::size_t>(c.side));
    for (const auto& [rows, cols] : kSizes) {
        const double w = c.side / static_cast<double>(cols), h = c.side / static_cast<double>(rows);
        if (w < 1.6 || h < 1.6) continue;
        for (int i = 0; i < c.side; ++i) {
            top[static_cast<std::size_t>(i)] = at(f, lo + i + 0.5, lo + 0.5 * h);
            // The right clock track from the bottom (dark) up, so that its first module is dark.
            right[static_cast<std::size_t>(i)] = at(f, hi - 0.5 * w, hi - i - 0.5);
        }
        Grid g;
        g.rows = rows;
        g.cols = cols;
        // A track whose dark modules do not all show (damage, a run merged by noise): a regular
        // pitch along it instead.
        g.xs = clockCentres(top, lo, cols);
        if (g.xs.empty()) {
            for (int k = 0; k < cols; ++k)
                g.xs.push_back(lo + (k + 0.5) * w);
        }
        auto up = clockCentres(right, 0, rows);
        if (up.empty()) {
            for (int k = 0; k < rows; ++k)
                up.push_back((k + 0.5) * h);
        }
        g.ys.resize(up.size());
        for (std::size_t r = 0; r < up.size(); ++r)
            g.ys[up.size() - 1 - r] = hi - up[r];
        std::vector<float> tv, rv;
        for (const double x : g.xs)
            tv.push_back(at(f, x, g.ys.front()));
        for (std::size_t r = 0; r < g.ys.size(); ++r)
            rv.push_back(at(f, g.xs.back(), g.ys[g.ys.size() - 1 - r]));
        g.score = 0.5 * (alternation(tv) + alternation(rv));
        // Prefer the finer of two sizes that fit equally well (a coarse size can fit a clock
        // track at half its pitch only where it misses every other module).
        if (g.score > best.score + 1e-9 || (g.score > best.score - 1e-9 && rows * cols > best.rows * best.cols)) {
            best = std::move(g);
        }
    }
    return best;
}

// Least-squares quadratic surface z = c0 + c1 x + c2 y + c3 x^2 + c4 xy + c5 y^2 (x, y in 0..1).
struct Surface {
    cv::Vec6d c{0, 0, 0, 0, 0, 0};
    [[nodiscard]] double operator()(double x, double y) const {
        return c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y;
    }
};

bool fitSurface(const std::vector<cv::Vec3d>& pts, Surface& s) {
    if (pts.size() < 12) return false;
    cv::Matx66d a = cv::Matx66d::zeros();
    cv::Vec6d b(0, 0, 0, 0, 0, 0);
    for (const auto& p : pts) {
        const cv::Vec6d f(1, p[0], p[1], p[0] * p[0], p[0] * p[1], p[1] * p[1]);
        a += f * f.t();
        b += f * p[2];
    }
    for (int i = 0; i < 6; ++i)
        a(i, i) += 1e-6;
    return cv::solve(a, b, s.c, cv::DECOMP_CHOLESKY);
}

// Whether a module of the finder patterns is dark (true), light (false) or data (none).
int finderModule(int r, int c, int rows, int cols) {
    if (c == 0 || r == rows - 1) return 1;
    if (r == 0) return c % 2 == 0 ? 1 : 0;
    if (c == cols - 1) return (rows - 1 - r) % 2 == 0 ? 1 : 0;
    return -1;
}

struct Sampled {
    std::vector<std::uint8_t> modules; // row-major, 1 = dark
    std::vector<float> certainty;      // |value - threshold| / (light - dark)
    double finder_score = 0, contrast = 0;
};

// Every module's value against dark and light surfaces: fitted first to the finder patterns,
// then twice to the modules classified by the previous fit.
Sampled sampleModules(const cv::Mat& f, const Grid& g) {
    const int rows = g.rows, cols = g.cols;
    std::vector<float> v(static_cast<std::size_t>(rows * cols));
    std::vector<cv::Vec2d> xy(v.size());
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) {
            const auto i = static_cast<std::size_t>(r * cols + c);
            v[i] = at(f, g.xs[static_cast<std::size_t>(c)], g.ys[static_cast<std::size_t>(r)]);
            xy[i] = {static_cast<double>(c) / (cols - 1), static_cast<double>(r) / (rows - 1)};
        }
    }
    std::vector<int> cls(v.size(), -1);
    for (int r = 0; r < rows; ++r)
        for (int c = 0; c < cols; ++c)
            cls[static_cast<std::size_t>(r * cols + c)] = finderModule(r, c, rows, cols);
    Surface dark, light;
    Sampled s;
    s.modules.assign(v.size(), 0);
    s.certainty.assign(v.size(), 0);
    for (int iter = 0; iter < 3; ++iter) {
        std::vector<cv::Vec3d> dp, lp;
        for (std::size_t i = 0; i < v.size(); ++i) {
            if (cls[i] == 1) dp.emplace_back(xy[i][0], xy[i][1], v[i]);
            if (cls[i] == 0) lp.emplace_back(xy[i][0], xy[i][1], v[i]);
        }
        if (!fitSurface(dp, dark) || !fitSurface(lp, light)) return {};
        int agree = 0, known = 0;
        double contrast = 0;
        for (int r = 0; r < rows; ++r) {
            for (int c = 0; c < cols; ++c) {
                const auto i = static_cast<std::size_t>(r * cols + c);
                const double d = dark(xy[i][0], xy[i][1]), l = light(xy[i][0], xy[i][1]);
                const double span = std::max(4.0, l - d);
                const bool is_dark = v[i] < 0.5 * (d + l);
                s.modules[i] = is_dark ? 1 : 0;
                s.certainty[i] = static_cast<float>(std::abs(v[i] - 0.5 * (d + l)) / span);
                contrast += l - d;
                const int expected = finderModule(r, c, rows, cols);
                if (expected >= 0) {
                    ++known;
                    agree += (expected == 1) == is_dark ? 1 : 0;
                }
                cls[i] = is_dark ? 1 : 0;
            }
        }
        s.finder_score = static_cast<double>(agree) / std::max(1, known);
        s.contrast = contrast / static_cast<double>(v.size());
    }
    return s;
}

// ZXing in pure mode on the grid drawn clean (3 px a module, 2 modules of quiet zone).
ZXing::Result decodeGrid(const std::vector<std::uint8_t>& modules, int rows, int cols, bool mirrored) {
    const int px = 3, quiet = 2;
    const int out_rows = mirrored ? cols : rows, out_cols = mirrored ? rows : cols;
    cv::Mat img((out_rows + 2 * quiet) * px, (out_cols + 2 * quiet) * px, CV_8UC1, cv::Scalar(255));
    for (int r = 0; r < out_rows; ++r) {
        for (int c = 0; c < out_cols; ++c) {
            // Mirrored about the anti-diagonal: the L finder stays at left and bottom.
            const int sr = mirrored ? rows - 1 - c : r, sc = mirrored ? cols - 1 - r : c;
            if (modules[static_cast<std::size_t>(sr * cols + sc)] != 0) {
                img(cv::Rect((c + quiet) * px, (r + quiet) * px, px, px)).setTo(0);
            }
        }
    }
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setIsPure(true);
    hints.setTryRotate(false);
    return readBarcode(img, hints);
}

// A square single-block symbol's codewords corrected with its least certain ones as erasures
// (more of them each try), redrawn; nothing where none corrects.
std::optional<std::vector<std::uint8_t>> correctedGrid(const Sampled& s, int size) {
    const auto layout = dmSquareLayout(size);
    if (!layout || layout->blocks != 1) return std::nullopt;
    std::vector<std::uint8_t> codewords;
    std::vector<std::pair<float, int>> order;
    if (!readDmCodewords(s.modules, size, codewords)) return std::nullopt;
    codewordsByCertainty(s.certainty, size, order);
    if (order.size() != codewords.size()) return std::nullopt;
    // Two codewords of the correction power kept back as a check against miscorrection.
    const int most = layout->error_codewords - kDmSpareCodewords;
    for (const int e : {most / 2, most}) {
        if (e <= 0) continue;
        std::vector<int> erasures(static_cast<std::size_t>(e));
        for (std::size_t k = 0; k < erasures.size(); ++k)
            erasures[k] = order[k].second;
        std::vector<std::uint8_t> fixed = codewords;
        if (!correctDmCodewords(fixed, *layout, erasures, kDmSpareCodewords)) continue;
        std::vector<std::uint8_t> modules;
        if (writeDmCodewords(fixed, size, modules)) return modules;
    }
    return std::nullopt;
}

double quadArea(const Quad& q) {
    double a = 0;
    for (std::size_t i = 0; i < 4; ++i)
        a += q[i].x * q[(i + 1) % 4].y - q[(i + 1) % 4].x * q[i].y;
    return a / 2;
}

} // namespace

std::optional<DataMatrixDetection> readBareByFinder(const cv::Mat& gray, const Quad& outline) {
    const double side = geometry::quadMeanSide(outline);
    if (side < 12) return std::nullopt;
    // The finder search on a crop of about the outline's own size; the grid on one enlarged.
    const int px = std::clamp(static_cast<int>(std::lround(1.5 * side)), 160, 560);
    const Crop first = warpCrop(gray, outline, std::clamp(static_cast<int>(std::lround(side)), 96, 320));
    // Dark where below the local mean by a share of the crop's contrast.
    cv::Mat dark;
    const int block = (first.side / 4) | 1;
    double c_threshold = 0;
    {
        cv::Mat inner = first.grey(cv::Rect(first.margin, first.margin, first.side, first.side)).clone().reshape(1, 1);
        cv::sort(inner, inner, cv::SORT_ASCENDING);
        const int n = inner.cols;
        const double range = inner.at<std::uint8_t>(0, n * 9 / 10) - inner.at<std::uint8_t>(0, n / 10);
        if (range < 10) return std::nullopt;
        c_threshold = std::max(2.0, 0.08 * range);
    }
    // The sides fitted twice: the second time on a crop of the first fit's outline (an outline
    // off by a rotation or a shift then lies square in its crop).
    std::array<SideFit, 4> sides;
    Crop crop = first;
    for (int pass = 0; pass < 2; ++pass) {
        if (pass == 1) {
            const Quad fitted = cornersOf(crop, sides);
            Quad q;
            for (std::size_t i = 0; i < 4; ++i)
                q[i] = toFrame(crop.to_frame, fitted[i].x, fitted[i].y);
            crop = warpCrop(gray, q, first.side);
        }
        cv::adaptiveThreshold(crop.grey, dark, 1, cv::ADAPTIVE_THRESH_MEAN_C, cv::THRESH_BINARY_INV, block,
                              c_threshold);
        for (int k = 0; k < 4; ++k) {
            sides[static_cast<std::size_t>(k)] = fitSide(crop, dark, k);
            if (!sides[static_cast<std::size_t>(k)].ok) return std::nullopt;
        }
    }
    // The L finder: two adjacent sides on their lines nearly everywhere, the other two much less.
    int pair = -1;
    double best = 0;
    for (int k = 0; k < 4; ++k) {
        const double s0 = sides[static_cast<std::size_t>(k)].on_line,
                     s1 = sides[static_cast<std::size_t>((k + 1) % 4)].on_line;
        const double o0 = sides[static_cast<std::size_t>((k + 2) % 4)].on_line,
                     o1 = sides[static_cast<std::size_t>((k + 3) % 4)].on_line;
        if (std::min(s0, s1) < 0.7 || std::min(s0, s1) - std::max(o0, o1) < 0.15 || std::min(o0, o1) < 0.2) continue;
        if (s0 + s1 - o0 - o1 > best) {
            best = s0 + s1 - o0 - o1;
            pair = k;
        }
    }
    if (pair < 0) return std::nullopt;
    const Quad fitted = cornersOf(crop, sides);
    Quad frame_quad;
    for (std::size_t i = 0; i < 4; ++i)
        frame_quad[i] = toFrame(crop.to_frame, fitted[i].x, fitted[i].y);
    // Upright: sides `pair` and `pair` + 1 become the bottom and the left (as in dm_bare.cpp).
    const auto turned = geometry::startingAt(frame_quad, (pair + 2) % 4);
    const Crop upright = warpCrop(gray, turned, px);
    cv::Mat f;
    upright.grey.convertTo(f, CV_32F);
    const Grid coarse = fitGrid(upright, f);
    if (coarse.rows == 0 || coarse.score < 0.8) return std::nullopt;
    // Module values: the crop smoothed over about a third of a module.
    const double module = upright.side / static_cast<double>(std::max(coarse.rows, coarse.cols));
    cv::GaussianBlur(f, f, {0, 0}, std::max(0.5, 0.2 * module));
    const Sampled s = sampleModules(f, coarse);
    if (s.modules.empty() || s.finder_score < 0.75) return std::nullopt;
    ZXing::Result r = decodeGrid(s.modules, coarse.rows, coarse.cols, false);
    if (!r.isValid()) r = decodeGrid(s.modules, coarse.rows, coarse.cols, true);
    if (!r.isValid() && coarse.rows == coarse.cols) {
        if (const auto fixed = correctedGrid(s, coarse.rows)) {
            r = decodeGrid(*fixed, coarse.rows, coarse.cols, false);
        }
    }
    if (!r.isValid()) return std::nullopt;
    DataMatrixDetection det;
    det.text = r.text();
    det.bytes.assign(r.bytes().begin(), r.bytes().end());
    det.symbol_size = coarse.cols;
    det.has_box = false;
    det.finder_score = s.finder_score;
    det.contrast = s.contrast;
    det.box = turned;
    return det;
}

void bareSymbolOutlines(const std::vector<ContourTree>& trees, const std::vector<int>& levels, double min_side_px,
                        std::vector<Quad>& out) {
    out.clear();
    std::vector<cv::Point> points, hull, poly;
    for (std::size_t t = 0; t < trees.size() && t < levels.size(); ++t) {
        const ContourTree& tree = trees[t];
        const double scale = std::ldexp(1.0, levels[t]);
        for (int i = 0; i < tree.size(); ++i) {
            const cv::Vec4i& h = tree.hierarchy[static_cast<std::size_t>(i)];
            if (h[2] < 0) continue;
            int depth = 0;
            for (int p = h[3]; p >= 0; p = tree.hierarchy[static_cast<std::size_t>(p)][3])
                ++depth;
            if (depth % 2 != 0) continue; // a hole, not ink
            int holes = 0;
            for (int c = h[2]; c >= 0 && holes < 3; c = tree.hierarchy[static_cast<std::size_t>(c)][0])
                ++holes;
            if (holes < 3) continue;
            const auto contour = tree.contour(i);
            if (contour.size() < 8) continue;
            points.assign(contour.begin(), contour.end());
            const cv::Rect box = cv::boundingRect(points);
            if (std::max(box.width, box.height) * scale < min_side_px) continue;
            cv::convexHull(points, hull);
            // The hull's quad: the polygon approximation loosened until four corners are left,
            // else the hull's least rectangle.
            Quad q;
            bool found = false;
            const double perimeter = cv::arcLength(hull, true);
            for (double eps = 0.02; eps <= 0.16 && !found; eps += 0.02) {
                cv::approxPolyDP(hull, poly, eps * perimeter, true);
                if (poly.size() == 4) {
                    for (std::size_t k = 0; k < 4; ++k)
                        q[k] = cv::Point2f(static_cast<float>((poly[k].x + 0.5) * scale - 0.5),
                                           static_cast<float>((poly[k].y + 0.5) * scale - 0.5));
                    found = true;
                }
                if (poly.size() < 4) break;
            }
            if (found && std::abs(quadArea(q)) < 0.9 * cv::contourArea(hull) * scale * scale) found = false;
            if (!found) {
                std::array<cv::Point2f, 4> r;
                cv::minAreaRect(hull).points(r.data());
                for (std::size_t k = 0; k < 4; ++k)
                    q[k] = (r[k] + cv::Point2f(0.5F, 0.5F)) * static_cast<float>(scale) - cv::Point2f(0.5F, 0.5F);
            }
            const double side = geometry::quadMeanSide(q);
            if (side < min_side_px) continue;
            const cv::Point2f centre = geometry::quadCentre(q);
            const bool seen = std::any_of(out.begin(), out.end(), [&](const Quad& o) {
                const double os = geometry::quadMeanSide(o);
                return cv::norm(geometry::quadCentre(o) - centre) < 0.15 * os && std::abs(os - side) < 0.2 * os;
            });
            if (!seen) out.push_back(q);
            if (out.size() >= kMaxBareOutlines) return; // a frame of many inky blobs: no more work
        }
    }
}

} // namespace fima::detect
