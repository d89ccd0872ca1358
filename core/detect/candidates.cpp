#include "core/detect/candidates.hpp"

#include "core/geometry/quad.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <span>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "core/detect/contours.hpp"
#include "core/detect/workspace.hpp"
#include "core/geometry/line_fit.hpp"
#include "core/geometry/polygon.hpp"

namespace fima::detect {
namespace {

// Finder box: inner side / outer side = 7/8 (docs/dah-pattern.md §2.3), so area ratio 0.766.
constexpr double kBoxAreaRatioMin = 0.62;
constexpr double kBoxAreaRatioMax = 0.90;
// A quad candidate's contour is at most this many times as long as its bounding box's perimeter
// (convex quads: up to ~1.1; with an occluder's bite, up to ~1.5).
constexpr double kMaxPerimeterToBox = 2.5;

// A non-owning view of points for OpenCV's shape functions (a Mat header: no allocation).
cv::Mat pointsMat(std::span<const cv::Point> pts) {
    return {static_cast<int>(pts.size()), 1, CV_32SC2, const_cast<cv::Point*>(pts.data())}; // NOLINT: read only
}

// The largest quadrilateral with its corners among the vertices of a convex polygon.
bool largestInscribedQuad(const std::vector<cv::Point>& hull, std::array<cv::Point, 4>& best) {
    const std::size_t h = hull.size();
    if (h < 4) return false;
    double best_area = -1;
    auto area = [](const cv::Point& a, const cv::Point& b, const cv::Point& c, const cv::Point& d) {
        return std::abs(static_cast<double>((a.x - c.x) * (b.y - d.y) - (b.x - d.x) * (a.y - c.y))) / 2;
    };
    for (std::size_t i = 0; i < h; ++i) {
        for (std::size_t j = i + 1; j < h; ++j) {
            for (std::size_t k = j + 1; k < h; ++k) {
                for (std::size_t l = k + 1; l < h; ++l) {
                    const double a = area(hull[i], hull[j], hull[k], hull[l]);
                    if (a > best_area) {
                        best_area = a;
                        best = {hull[i], hull[j], hull[k], hull[l]};
                    }
                }
            }
        }
    }
    return best_area > 0;
}

// The quad whose sides run along the four longest edges of a convex polygon: it restores a
// corner the polygon cuts off (a Data Matrix's top-right module is white; an occluder may hide a
// marker's corner).
bool quadFromLongestEdges(const std::vector<cv::Point>& poly, std::array<cv::Point, 4>& out,
                          std::vector<std::pair<double, std::size_t>>& edges) {
    const std::size_t n = poly.size();
    edges.clear();
    for (std::size_t i = 0; i < n; ++i)
        edges.emplace_back(cv::norm(poly[(i + 1) % n] - poly[i]), i);
    std::sort(edges.begin(), edges.end(), std::greater<>());
    std::array<std::size_t, 4> pick{edges[0].second, edges[1].second, edges[2].second, edges[3].second};
    std::sort(pick.begin(), pick.end());
    for (std::size_t k = 0; k < 4; ++k) {
        const cv::Point2d a0 = poly[pick[k]], a1 = poly[(pick[k] + 1) % n];
        const cv::Point2d b0 = poly[pick[(k + 1) % 4]], b1 = poly[(pick[(k + 1) % 4] + 1) % n];
        const cv::Point2d da = a1 - a0, db = b1 - b0;
        const double det = da.x * db.y - da.y * db.x;
        if (std::abs(det) < 1e-9) return false;
        const double t = ((b0.x - a0.x) * db.y - (b0.y - a0.y) * db.x) / det;
        const cv::Point2d p = a0 + da * t;
        out[(k + 1) % 4] = cv::Point(cvRound(p.x), cvRound(p.y));
    }
    return cv::isContourConvex(pointsMat(out));
}

// The contour as a convex quad in full-resolution coordinates, or nothing. A contour that is not
// a clean quad (an occluder bites into it or leans on it) is replaced by the largest quad on its
// convex hull, if that quad covers nearly all of the hull.
bool toQuad(std::span<const cv::Point> contour, int level, double min_side, Quad& out, QuadScratch& ws) {
    if (contour.size() < 4) return false;
    const cv::Mat contour_mat = pointsMat(contour);
    const double perimeter = cv::arcLength(contour_mat, true);
    if (perimeter < 4 * min_side) return false;
    // A convex quad's perimeter is at most its bounding box's (an occluder's bite or the chain's
    // staircase add a little): a contour far longer is a ragged blob of texture, often of
    // thousands of points, not worth approximating.
    const geometry::PointBounds b = geometry::boundsOf(contour);
    if (perimeter > kMaxPerimeterToBox * 2.0 * (b.max_x - b.min_x + b.max_y - b.min_y + 2)) return false;
    auto& poly = ws.poly;
    auto& hull = ws.hull;
    auto& reduced = ws.reduced;
    geometry::approxClosedPolygon(contour, 0.05 * perimeter, poly, ws.stack);
    std::array<cv::Point, 4> corners;
    if (poly.size() == 4 && cv::isContourConvex(pointsMat(poly))) {
        std::copy(poly.begin(), poly.end(), corners.begin());
        // A side of alternating modules (a Data Matrix's clock track) pulls the approximation
        // inward; the convex hull's largest quad then holds the symbol's true corners.
        geometry::convexHullOf(contour, hull, ws.hull_scratch);
        geometry::approxClosedPolygon(hull, 0.01 * perimeter, reduced, ws.stack);
        std::array<cv::Point, 4> on_hull;
        if (reduced.size() > 4 && reduced.size() <= 8 && quadFromLongestEdges(reduced, on_hull, ws.edges)) {
            const double hull_area = cv::contourArea(pointsMat(hull)), area = cv::contourArea(pointsMat(on_hull));
            if (area > 1.03 * cv::contourArea(pointsMat(corners)) && area >= 0.98 * hull_area &&
                area <= 1.12 * hull_area) {
                corners = on_hull;
            }
        }
    } else {
        if (poly.size() < 4 || poly.size() > 12) return false;
        geometry::convexHullOf(contour, hull, ws.hull_scratch);
        geometry::approxClosedPolygon(hull, 0.015 * perimeter, reduced, ws.stack);
        if (reduced.size() > 14) geometry::approxClosedPolygon(hull, 0.03 * perimeter, reduced, ws.stack);
        if (!largestInscribedQuad(reduced, corners)) return false;
        const double hull_area = cv::contourArea(pointsMat(hull));
        if (cv::contourArea(pointsMat(corners)) < 0.85 * hull_area || cv::contourArea(contour_mat) < 0.6 * hull_area) {
            return false;
        }
    }
    const double s = static_cast<double>(1 << level);
    for (std::size_t i = 0; i < 4; ++i) {
        // A level's pixel centre x sits at (x + 0.5) * s - 0.5 in the frame.
        out[i] = cv::Point2f(static_cast<float>((corners[i].x + 0.5) * s - 0.5),
                             static_cast<float>((corners[i].y + 0.5) * s - 0.5));
        if (cv::norm(corners[i] - corners[(i + 1) % 4]) < min_side) return false;
    }
    if (geometry::quadArea(out) < 0) std::reverse(out.begin(), out.end());
    return true;
}

bool sameQuad(const Quad& a, const Quad& b) {
    const double sa = geometry::quadMeanSide(a), sb = geometry::quadMeanSide(b);
    return cv::norm(geometry::quadCentre(a) - geometry::quadCentre(b)) < 0.15 * std::min(sa, sb) && sa / sb > 0.8 &&
           sa / sb < 1.25;
}

bool nearBorder(const Quad& q, cv::Size frame, double margin) {
    return std::any_of(q.begin(), q.end(), [&](const cv::Point2f& p) {
        return p.x < margin || p.y < margin || p.x > frame.width - 1 - margin || p.y > frame.height - 1 - margin;
    });
}

} // namespace

namespace {

// The 2x2 mean, rounded: what cv::resize(INTER_AREA) computes for an exact half. An odd last
// row or column is left out, so that pixel (x, y) of level k is the mean of the frame's pixels
// [x 2^k, (x + 1) 2^k) x [y 2^k, (y + 1) 2^k) on every level, the scale the candidates' corners are
// mapped back with (cv::resize would stretch 135 rows into 67, up to a level pixel off at the
// far edge, and allocate a buffer every frame).
void halve(const cv::Mat& src, cv::Mat& dst) {
    dst.create(src.rows / 2, src.cols / 2, CV_8UC1);
    // Eight output pixels at a time: 16 source bytes of each row read as eight 16-bit lanes, a
    // lane's low byte plus its high byte is a pixel pair's sum (GCC's and clang's vector
    // extensions: SSE2 or NEON, whichever the target has).
    using U16x8 = std::uint16_t __attribute__((vector_size(16)));
    using U8x8 = std::uint8_t __attribute__((vector_size(8)));
    const int wide = dst.cols / 8 * 8;
    for (int y = 0; y < dst.rows; ++y) {
        const uchar* a = src.ptr<uchar>(2 * y);
        const uchar* b = src.ptr<uchar>(2 * y + 1);
        uchar* d = dst.ptr<uchar>(y);
        for (int x = 0; x < wide; x += 8) {
            U16x8 va, vb;
            const auto i = static_cast<std::ptrdiff_t>(2) * x;
            std::memcpy(&va, a + i, sizeof va);
            std::memcpy(&vb, b + i, sizeof vb);
            const U16x8 sum = (va & 0xFF) + (va >> 8) + (vb & 0xFF) + (vb >> 8) + 2;
            const U8x8 out = __builtin_convertvector(sum >> 2, U8x8);
            std::memcpy(d + x, &out, sizeof out);
        }
        for (int x = wide; x < dst.cols; ++x) {
            const auto i = static_cast<std::size_t>(2 * x);
            d[x] = static_cast<uchar>((a[i] + a[i + 1] + b[i] + b[i + 1] + 2) >> 2);
        }
    }
}

} // namespace

void buildPyramid(const cv::Mat& gray, int levels, ImagePyramid& pyramid) {
    CV_Assert(gray.type() == CV_8UC1);
    int count = 1;
    for (int w = gray.cols, h = gray.rows; count < std::max(1, levels) && w >= 16 && h >= 16; ++count) {
        w /= 2;
        h /= 2;
    }
    pyramid.levels.resize(static_cast<std::size_t>(count));
    pyramid.levels[0] = gray;
    for (std::size_t k = 1; k < pyramid.levels.size(); ++k)
        halve(pyramid.levels[k - 1], pyramid.levels[k]);
}

void candidateLevels(const DetectorOptions& options, cv::Size frame, std::vector<int>& levels) {
    int level = 0;
    while (options.min_marker_side_px / std::pow(2.0, level + 1) >= options.min_side_at_level &&
           (frame.width >> (level + 1)) >= 64) {
        ++level;
    }
    levels.clear();
    levels.push_back(level);
    for (int k = 1; k <= options.extra_levels && (frame.width >> (level + k)) >= 64; ++k)
        levels.push_back(level + k);
}

namespace {

using I32x4 = std::int32_t __attribute__((vector_size(16)));
using U16x8 = std::uint16_t __attribute__((vector_size(16)));

// Four running sums from `carry` (its lanes all the sum before them) over the four lanes of v.
inline I32x4 scanFour(I32x4 v, I32x4 carry) {
    const I32x4 zero{};
    v += __builtin_shufflevector(zero, v, 0, 4, 5, 6);
    v += __builtin_shufflevector(zero, v, 0, 1, 4, 5);
    return v + carry;
}

inline I32x4 lastLane(I32x4 v) { return __builtin_shufflevector(v, v, 3, 3, 3, 3); }

// Columns x .. x + 7 of 16-bit sums widened to two vectors of 32 bits (interleaved with zeros:
// the low half of each 32-bit lane on a little-endian machine).
inline std::pair<I32x4, I32x4> widenEight(const std::uint16_t* c, int x) {
    U16x8 raw;
    std::memcpy(&raw, c + x, sizeof raw);
    const U16x8 zero{};
    return {reinterpret_cast<I32x4>(__builtin_shufflevector(raw, zero, 0, 8, 1, 9, 2, 10, 3, 11)),
            reinterpret_cast<I32x4>(__builtin_shufflevector(raw, zero, 4, 12, 5, 13, 6, 14, 7, 15))};
}
inline std::pair<I32x4, I32x4> widenEight(const int* c, int x) {
    std::pair<I32x4, I32x4> v;
    std::memcpy(&v.first, c + x, sizeof v.first);
    std::memcpy(&v.second, c + x + 4, sizeof v.second);
    return v;
}

// out[x] = s + c[0] + ... + c[x] for x < w, and s advanced to the last, for two rows at once (c0
// into out0 from s0, c1 into out1 from s1): eight columns a step, each four's running sums in two
// shifted additions and the carry of the four before (a serial sum costs a load, an add and a
// store a column and row); the scalar loop for the tail and for big-endian targets.
template <typename Col>
void prefixSums(const Col* c0, const Col* c1, int w, int* out0, int* out1, int& s0, int& s1) {
    int x = 0;
    if constexpr (std::endian::native == std::endian::little) {
        I32x4 carry0 = {s0, s0, s0, s0}, carry1 = {s1, s1, s1, s1};
        for (; x + 8 <= w; x += 8) {
            const auto [a0, b0] = widenEight(c0, x);
            const auto [a1, b1] = widenEight(c1, x);
            const I32x4 lo0 = scanFour(a0, carry0), lo1 = scanFour(a1, carry1);
            const I32x4 hi0 = scanFour(b0, lastLane(lo0)), hi1 = scanFour(b1, lastLane(lo1));
            std::memcpy(out0 + x, &lo0, sizeof lo0);
            std::memcpy(out0 + x + 4, &hi0, sizeof hi0);
            std::memcpy(out1 + x, &lo1, sizeof lo1);
            std::memcpy(out1 + x + 4, &hi1, sizeof hi1);
            carry0 = lastLane(hi0);
            carry1 = lastLane(hi1);
        }
        s0 = carry0[0];
        s1 = carry1[0];
    }
    for (; x < w; ++x) {
        out0[x] = s0 += c0[x];
        out1[x] = s1 += c1[x];
    }
}

// binarize's rows with column sums of type Col (16 bits where the window's column of 255s fits).
template <typename Col>
void thresholdRows(const cv::Mat& level_image, const DetectorOptions& options, cv::Mat& binary,
                   ThresholdScratch& scratch, std::vector<Col>& cols, std::vector<Col>& next) {
    const int w = level_image.cols, h = level_image.rows;
    const int window = std::max(3, options.threshold_window | 1), r = window / 2;
    // cv::adaptiveThreshold (THRESH_BINARY_INV): ink where src - mean <= -floor(C), with the mean
    // rounded to an integer. mean >= t <=> 2 * sum >= area * (2t - 1) (an odd area never rounds
    // a half), so no division: with t = src + floor(C), ink where 2 * sum + bias >= 2 * area * src,
    // bias = area * (1 - 2 floor(C)).
    const int area = window * window;
    const int bias = area * (1 - 2 * static_cast<int>(std::floor(options.threshold_offset)));
    auto& prefix = scratch.row_prefix;
    cols.assign(static_cast<std::size_t>(w), 0);
    prefix.resize(static_cast<std::size_t>(w + 2 * r + 1));
    auto row = [&](int y) { return level_image.ptr<uchar>(std::clamp(y, 0, h - 1)); };
    Col* const c = cols.data();
    int* const pre = prefix.data();
    for (int k = -r; k <= r; ++k) {
        const uchar* src = row(k);
        for (int x = 0; x < w; ++x)
            c[x] = static_cast<Col>(c[x] + src[x]);
    }
    // Two rows at a time: the prefix sums of row y's column sums and of row y + 1's (row y's
    // plus the row entering the window, minus the one leaving it) in one loop, two independent
    // running sums, so the second costs the processor little beyond the first.
    auto& next_prefix = scratch.next_row_prefix;
    next.resize(static_cast<std::size_t>(w));
    next_prefix.resize(prefix.size());
    Col* const c1 = next.data();
    int* const pre1 = next_prefix.data();
    // 2 * area * src as a 16-bit by 16-bit product into 32 bits where 2 * area fits 16 bits
    // (windows up to 181 px): SSE2 and NEON multiply so, where a 32-bit product costs several
    // instructions on SSE2.
    const bool narrow = 2 * area <= std::numeric_limits<std::uint16_t>::max();
    const auto twice_area = static_cast<std::uint16_t>(narrow ? 2 * area : 0);
    const auto compare = [&](int y, const int* p) {
        // The box sum of x is p[x + 2r + 1] - p[x] (a straight loop the compiler vectorises).
        const uchar* src = level_image.ptr<uchar>(y);
        uchar* dst = binary.ptr<uchar>(y);
        const int* hi = p + (static_cast<std::ptrdiff_t>(2) * r + 1);
        if (narrow) {
            for (int x = 0; x < w; ++x) {
                const auto product = static_cast<int>(static_cast<std::uint32_t>(std::uint16_t{src[x]}) * twice_area);
                dst[x] = 2 * (hi[x] - p[x]) + bias >= product ? 255 : 0;
            }
        } else {
            for (int x = 0; x < w; ++x)
                dst[x] = 2 * (hi[x] - p[x]) + bias >= 2 * area * src[x] ? 255 : 0;
        }
    };
    for (int y = 0; y < h; y += 2) {
        const bool pair = y + 1 < h;
        // Row y + 1's column sums; the prefix sums replicated r columns beyond both ends, in
        // loops split so that no index is clamped inside them.
        const uchar* add = row(y + 1 + r);
        const uchar* sub = row(y - r);
        int s0 = 0, s1 = 0;
        pre[0] = pre1[0] = 0;
        int i = 1;
        if (pair) {
            for (int x = 0; x < w; ++x)
                c1[x] = static_cast<Col>(c[x] + add[x] - sub[x]);
            for (int k = 0; k < r; ++k, ++i) {
                pre[i] = s0 += c[0];
                pre1[i] = s1 += c1[0];
            }
            prefixSums(c, c1, w, pre + i, pre1 + i, s0, s1);
            i += w;
            for (int k = 0; k < r; ++k, ++i) {
                pre[i] = s0 += c[w - 1];
                pre1[i] = s1 += c1[w - 1];
            }
            compare(y, pre);
            compare(y + 1, pre1);
            if (y + 2 < h) {
                const uchar* add2 = row(y + 2 + r);
                const uchar* sub2 = row(y + 1 - r);
                for (int x = 0; x < w; ++x)
                    c[x] = static_cast<Col>(c1[x] + add2[x] - sub2[x]);
            }
        } else {
            for (int k = 0; k < r; ++k, ++i)
                pre[i] = s0 += c[0];
            for (int x = 0; x < w; ++x, ++i)
                pre[i] = s0 += c[x];
            for (int k = 0; k < r; ++k, ++i)
                pre[i] = s0 += c[w - 1];
            compare(y, pre);
        }
    }
}

} // namespace

void binarize(const cv::Mat& level_image, const DetectorOptions& options, cv::Mat& binary, ThresholdScratch& scratch) {
    CV_Assert(level_image.type() == CV_8UC1);
    binary.create(level_image.rows, level_image.cols, CV_8UC1);
    // A column of the window sums at most window * 255: 16 bits up to a 257-row window (twice
    // the lanes of 32-bit sums in the column updates).
    const int window = std::max(3, options.threshold_window | 1);
    if (window * 255 <= std::numeric_limits<std::uint16_t>::max()) {
        thresholdRows(level_image, options, binary, scratch, scratch.column_sums16, scratch.next_column_sums16);
    } else {
        thresholdRows(level_image, options, binary, scratch, scratch.column_sums, scratch.next_column_sums);
    }
}

void filterContours(const std::vector<ContourTree>& trees, const std::vector<int>& levels, cv::Size frame,
                    const DetectorOptions& options, FilterScratch& scratch, Candidates& out) {
    // Traversal 1: every contour that has children and is a convex quad.
    auto& quads = scratch.quads;
    quads.clear();
    for (std::size_t t = 0; t < trees.size() && t < levels.size(); ++t) {
        const ContourTree& tree = trees[t];
        const int level = levels[t];
        const double min_side = options.min_side_at_level * 0.6;
        for (int i = 0; i < tree.size(); ++i) {
            const cv::Vec4i& h = tree.hierarchy[static_cast<std::size_t>(i)];
            if (h[2] < 0) continue; // no children: noise, or a solid blob
            LevelQuad lq;
            if (!toQuad(tree.contour(i), level, min_side, lq.quad, scratch.quad)) continue;
            int depth = 0;
            for (int p = h[3]; p >= 0; p = tree.hierarchy[static_cast<std::size_t>(p)][3])
                ++depth;
            lq.ink = depth % 2 == 0;
            lq.level = level;
            lq.contour = i;
            lq.parent = h[3];
            quads.push_back(lq);
        }
    }

    // Traversal 2: an ink quad with a concentric hole quad of the box's proportions is a DM region.
    auto& found = scratch.found;
    found.clear();
    for (const auto& q : quads) {
        // The margin counts from the centre of the level's outermost pixels: a contour along the
        // image's edge (a dark corner of the frame) is dropped on every level. A level covers the
        // frame's first (side >> level) << level pixels of each side (an odd last row is left out).
        const double margin = options.border_margin_px + ((1 << q.level) - 1) / 2.0;
        const cv::Size covered((frame.width >> q.level) << q.level, (frame.height >> q.level) << q.level);
        if (!q.ink || nearBorder(q.quad, covered, margin)) continue;
        bool dm = false;
        const double area = geometry::quadArea(q.quad);
        for (const auto& hole : quads) {
            if (hole.ink || hole.level != q.level || hole.parent != q.contour) continue;
            const double ratio = geometry::quadArea(hole.quad) / area;
            if (ratio > kBoxAreaRatioMin && ratio < kBoxAreaRatioMax &&
                cv::norm(geometry::quadCentre(hole.quad) - geometry::quadCentre(q.quad)) <
                    0.08 * geometry::quadMeanSide(q.quad)) {
                dm = true;
                break;
            }
        }
        // The same quad seen on two levels: keep the finer level's.
        bool duplicate = false;
        for (auto& f : found) {
            if (f.dm == dm && sameQuad(f.quad, q.quad)) {
                duplicate = true;
                break;
            }
        }
        if (!duplicate) found.push_back({q.quad, q.level, dm});
    }

    // Of two concentric quads of similar size, drop the smaller: a DM symbol inside its box, a
    // centred block of an ArUco's data. (Two sub-markers merged on a coarse level, or a card
    // around the whole pattern, are not concentric with what they hold, which stays.)
    out.dm_regions.clear();
    out.arucos.clear();
    out.nested.clear();
    for (std::size_t i = 0; i < found.size(); ++i) {
        const cv::Point2f c = geometry::quadCentre(found[i].quad);
        const double a = geometry::quadArea(found[i].quad);
        bool contained = false;
        for (std::size_t j = 0; j < found.size() && !contained; ++j) {
            const double aj = geometry::quadArea(found[j].quad);
            contained =
                j != i && aj > 1.3 * a && aj < 2.8 * a && geometry::insideConvexQuad(found[j].quad, c) &&
                cv::norm(geometry::quadCentre(found[j].quad) - c) < 0.15 * geometry::quadMeanSide(found[j].quad);
        }
        if (contained) {
            if (!found[i].dm) out.nested.push_back({found[i].quad, found[i].level});
            continue;
        }
        if (found[i].dm) {
            out.dm_regions.push_back({found[i].quad, -1, found[i].level});
        } else {
            out.arucos.push_back({found[i].quad, found[i].level});
        }
    }

    // Room for more candidates than this frame had (the next frame's fit without reallocation).
    for (auto* v : {&scratch.quads}) {
        if (v->capacity() < v->size() + v->size() / 2 + 8) v->reserve(2 * v->size() + 16);
    }
    if (found.capacity() < found.size() + found.size() / 2 + 8) found.reserve(2 * found.size() + 16);
    if (out.arucos.capacity() < out.arucos.size() + 8) out.arucos.reserve(2 * out.arucos.size() + 16);
    if (out.nested.capacity() < out.nested.size() + 8) out.nested.reserve(2 * out.nested.size() + 16);
    if (out.dm_regions.capacity() < out.dm_regions.size() + 8) out.dm_regions.reserve(2 * out.dm_regions.size() + 16);

    // Friends: two DM regions of one pattern, diagonal cells: 9a*sqrt(2) / 8a = 1.59 sides apart.
    for (std::size_t i = 0; i < out.dm_regions.size(); ++i) {
        for (std::size_t j = i + 1; j < out.dm_regions.size(); ++j) {
            auto& a = out.dm_regions[i];
            auto& b = out.dm_regions[j];
            const double sa = geometry::quadMeanSide(a.box), sb = geometry::quadMeanSide(b.box);
            const double d = cv::norm(geometry::quadCentre(a.box) - geometry::quadCentre(b.box)) / ((sa + sb) / 2);
            if (sa / sb > 0.6 && sa / sb < 1.66 && d > 1.3 && d < 2.1 && a.friend_index < 0 && b.friend_index < 0) {
                a.friend_index = static_cast<int>(j);
                b.friend_index = static_cast<int>(i);
            }
        }
    }
}

namespace {

// profile[k + half] = the bilinear grey value at base + k * step, k in [-half, half]; where the
// whole segment lies inside the image (both ends: it is straight), without the clamping of
// geometry::bilinearAt, in float (the same values within 1e-4 grey levels).
void sampleProfile(const cv::Mat& gray, cv::Point2f base, cv::Point2f step, int half, float* profile) {
    const cv::Point2f first = base - step * static_cast<float>(half), last = base + step * static_cast<float>(half);
    const float max_x = static_cast<float>(gray.cols) - 1.001F, max_y = static_cast<float>(gray.rows) - 1.001F;
    const auto inside = [&](cv::Point2f p) { return p.x >= 0 && p.y >= 0 && p.x <= max_x && p.y <= max_y; };
    if (!inside(first) || !inside(last)) {
        for (int k = -half; k <= half; ++k) {
            const cv::Point2f p = base + step * static_cast<float>(k);
            profile[k + half] = geometry::bilinearAt(gray, p.x, p.y);
        }
        return;
    }
    const uchar* data = gray.data;
    const auto row_step = static_cast<std::ptrdiff_t>(gray.step);
    for (int k = 0; k <= 2 * half; ++k) {
        const float x = first.x + step.x * static_cast<float>(k), y = first.y + step.y * static_cast<float>(k);
        profile[k] = geometry::bilinearInside(data, row_step, x, y);
    }
}

// One pass of refineQuad: each side's edge searched within `search_px` of where `quad` puts it.
// Nothing where a side has too few edge points or two sides do not cross near a corner.
std::optional<Quad> refinePass(const cv::Mat& gray, const Quad& quad, double search_px, RefineScratch& scratch) {
    std::array<cv::Vec4f, 4> lines;
    for (std::size_t i = 0; i < 4; ++i) {
        const cv::Point2f a = quad[i], b = quad[(i + 1) % 4];
        const cv::Point2f d = b - a;
        const float len = static_cast<float>(cv::norm(d));
        if (len < 4) return std::nullopt;
        const cv::Point2f dir = d * (1.0F / len);
        const cv::Point2f out(dir.y, -dir.x); // outward normal of a clockwise quad (y down)
        const int samples = std::clamp(static_cast<int>(len / 4), 6, 24);
        // Half-pixel steps for narrow searches; no more than ~12 steps each way for wide ones
        // (the edge is located between samples by interpolation either way).
        const float step = std::max(0.5F, static_cast<float>(search_px) / 12.0F);
        const int half = std::max(2, static_cast<int>(std::ceil(search_px / step)));
        auto& points = scratch.points;
        auto& profile = scratch.profile;
        points.clear();
        profile.resize(static_cast<std::size_t>(2 * half + 1));
        for (int s = 0; s < samples; ++s) {
            const float t = 0.1F + 0.8F * static_cast<float>(s) / static_cast<float>(samples - 1);
            const cv::Point2f base = a + d * t;
            sampleProfile(gray, base, out * step, half, profile.data());
            // Strongest dark-to-light step going outward.
            int best = -1;
            float best_grad = 4.0F; // grey levels per half pixel: below this there is no edge
            for (int k = 1; k < 2 * half; ++k) {
                const float g = profile[static_cast<std::size_t>(k + 1)] - profile[static_cast<std::size_t>(k - 1)];
                if (g > best_grad) {
                    best_grad = g;
                    best = k;
                }
            }
            if (best <= 1 || best >= 2 * half - 1) continue;
            // The edge is where the profile crosses halfway between its dark and light levels
            // (for a blurred step, the true edge; the gradient's peak is biased by sampling).
            const auto first = profile.begin();
            const float dark = *std::min_element(first, first + best + 1);
            const float light = *std::max_element(first + best, profile.end());
            const float mid = (dark + light) / 2;
            int k = best;
            while (k > 0 && profile[static_cast<std::size_t>(k)] > mid)
                --k;
            while (k + 1 < 2 * half && profile[static_cast<std::size_t>(k + 1)] <= mid)
                ++k;
            const float p0 = profile[static_cast<std::size_t>(k)], p1 = profile[static_cast<std::size_t>(k + 1)];
            if (!(p0 <= mid && p1 > mid)) continue;
            const float crossing = static_cast<float>(k) + (mid - p0) / (p1 - p0);
            points.push_back(base + out * ((crossing - static_cast<float>(half)) * step));
        }
        if (points.size() < 4) return std::nullopt;
        lines[i] = geometry::fitLineHuber(points, scratch.weights);
        // Edge points an occluder displaced (a disc across the edge moves the step by up to its
        // size) still pull a Huber fit, the more the nearer the corner: points farther than 1 px
        // and 3 times the median distance from the line are dropped and the line fitted again.
        auto& dist = scratch.profile;
        dist.clear();
        const cv::Vec4f l = lines[i];
        auto distanceOf = [&](const cv::Point2f& p) { return std::abs((p.x - l[2]) * l[1] - (p.y - l[3]) * l[0]); };
        for (const auto& p : points)
            dist.push_back(distanceOf(p));
        const auto mid = dist.begin() + static_cast<std::ptrdiff_t>(dist.size() / 2);
        std::nth_element(dist.begin(), mid, dist.end());
        const float cut = std::max(1.0F, 3.0F * *mid);
        const auto kept =
            std::remove_if(points.begin(), points.end(), [&](const cv::Point2f& p) { return distanceOf(p) > cut; });
        if (kept != points.end() && kept - points.begin() >= 4) {
            points.erase(kept, points.end());
            lines[i] = geometry::fitLineHuber(points, scratch.weights);
        }
    }
    Quad refined;
    for (std::size_t i = 0; i < 4; ++i) {
        // Corner i lies on side i-1 (ending at it) and side i (starting at it).
        const cv::Vec4f& l1 = lines[(i + 3) % 4];
        const cv::Vec4f& l2 = lines[i];
        const double det = static_cast<double>(l1[0]) * l2[1] - static_cast<double>(l1[1]) * l2[0];
        if (std::abs(det) < 1e-6) return std::nullopt;
        const double dx = l2[2] - l1[2], dy = l2[3] - l1[3];
        const double t = (dx * l2[1] - dy * l2[0]) / det;
        refined[i] = cv::Point2f(static_cast<float>(l1[2] + t * l1[0]), static_cast<float>(l1[3] + t * l1[1]));
        if (cv::norm(refined[i] - quad[i]) > 3 * search_px + 2) return std::nullopt;
    }
    return refined;
}

} // namespace

Quad refineQuad(const cv::Mat& gray, const Quad& quad, double search_px, RefineScratch& scratch) {
    // A corner far off (an occluder cut it, or the contour's hull missed it) tilts the search
    // band of both its sides, so that the edge near it lies outside the band: one pass moves it
    // part of the way. Passes are repeated while a corner still moves by more than 1 px (at most
    // three), and the result stays within the first pass's reach of `quad`.
    // A later pass searches only as far as the last one moved a corner, plus room for both of
    // the blurred edge's plateaus (kPlateauPx, which the edge's mid level is taken between).
    constexpr double kPlateauPx = 2.5, kMinSearchPx = 3.5;
    Quad current = quad;
    double search = search_px;
    for (int pass = 0; pass < 3; ++pass) {
        const auto refined = refinePass(gray, current, search, scratch);
        if (!refined) break;
        double moved = 0, drift = 0;
        for (std::size_t i = 0; i < 4; ++i) {
            moved = std::max(moved, cv::norm((*refined)[i] - current[i]));
            drift = std::max(drift, cv::norm((*refined)[i] - quad[i]));
        }
        if (drift > 3 * search_px + 2) break;
        current = *refined;
        if (moved <= 1.0) break;
        search = std::min(search_px, std::max(kMinSearchPx, moved + kPlateauPx));
    }
    return current;
}

} // namespace fima::detect
