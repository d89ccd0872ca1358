#include "core/geometry/polygon.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace fima::geometry {
namespace {

// Capacity for `n` elements and as many again: the next, slightly longer contour fits.
template <typename Vector>
void reserveFor(Vector& v, std::size_t n) {
    if (v.capacity() < n) v.reserve(2 * n + 64);
}

// scratch.sorted: the indices of `points` ordered by x, then y, then index. Short lists by
// comparison; longer ones by two stable counting sorts, by y and then by x, over the points'
// bounding box (a contour's points span a few hundred pixels at most, so the counts are short).
void sortByXThenY(std::span<const cv::Point> points, HullScratch& scratch) {
    const int n = static_cast<int>(points.size());
    auto& sorted = scratch.sorted;
    sorted.resize(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i)
        sorted[static_cast<std::size_t>(i)] = i;
    const PointBounds box = boundsOf(points); // not a structured binding: lambdas capture it
    const auto span_x = static_cast<std::int64_t>(box.max_x) - box.min_x;
    const auto span_y = static_cast<std::int64_t>(box.max_y) - box.min_y;
    if (n < 64 || span_x > 4 * static_cast<std::int64_t>(n) || span_y > 4 * static_cast<std::int64_t>(n)) {
        std::sort(sorted.begin(), sorted.end(), [&](int a, int b) {
            const cv::Point pa = points[static_cast<std::size_t>(a)], pb = points[static_cast<std::size_t>(b)];
            if (pa.x != pb.x) return pa.x < pb.x;
            if (pa.y != pb.y) return pa.y < pb.y;
            return a < b;
        });
        return;
    }
    auto& counts = scratch.counts;
    auto& by_y = scratch.by_y;
    reserveFor(by_y, points.size());
    by_y.resize(static_cast<std::size_t>(n));
    // One stable counting pass: `to` is `from` ordered by key(point) in [0, span], ties kept.
    const auto pass = [&](const std::vector<int>& from, std::vector<int>& to, std::int64_t span, auto key) {
        reserveFor(counts, static_cast<std::size_t>(span) + 2);
        counts.assign(static_cast<std::size_t>(span) + 2, 0);
        for (const int i : from)
            ++counts[static_cast<std::size_t>(key(points[static_cast<std::size_t>(i)])) + 1];
        for (std::size_t k = 1; k < counts.size(); ++k)
            counts[k] += counts[k - 1];
        for (const int i : from)
            to[static_cast<std::size_t>(counts[static_cast<std::size_t>(key(points[static_cast<std::size_t>(i)]))]++)] =
                i;
    };
    pass(sorted, by_y, span_y, [&](const cv::Point& p) { return p.y - box.min_y; });
    pass(by_y, sorted, span_x, [&](const cv::Point& p) { return p.x - box.min_x; });
}

} // namespace

void approxClosedPolygon(std::span<const cv::Point> curve, double epsilon, std::vector<cv::Point>& out,
                         std::vector<cv::Vec2i>& stack) {
    out.clear();
    stack.clear();
    const int n = static_cast<int>(curve.size());
    if (n == 0) return;
    reserveFor(out, curve.size());
    reserveFor(stack, curve.size());
    const double eps2 = epsilon * epsilon;
    auto at = [&](int i) { return curve[static_cast<std::size_t>(i)]; };

    // 1. Two approximately farthest points: from point 0, the farthest one, and so on, three times.
    int start = 0, offset = 0;
    bool within = false;
    for (int iter = 0; iter < 3; ++iter) {
        start = (start + offset) % n;
        const cv::Point s = at(start);
        double best = 0;
        for (int j = 1; j < n; ++j) {
            const cv::Point p = at((start + j) % n);
            const double dx = p.x - s.x, dy = p.y - s.y;
            const double d = dx * dx + dy * dy;
            if (d > best) {
                best = d;
                offset = j;
            }
        }
        within = best <= eps2;
    }
    if (within) {
        out.push_back(at(start));
    } else {
        const int far = (start + offset) % n;
        stack.emplace_back(far, start); // the second half, done last
        stack.emplace_back(start, far);
    }

    // 2. Split each run at its farthest point from the chord until it lies within epsilon.
    while (!stack.empty()) {
        const cv::Vec2i run = stack.back();
        stack.pop_back();
        const cv::Point a = at(run[0]), b = at(run[1]);
        int pos = (run[0] + 1) % n;
        bool keep = true;
        int split = 0;
        if (pos != run[1]) {
            const double dx = b.x - a.x, dy = b.y - a.y;
            double best = 0;
            for (; pos != run[1]; pos = (pos + 1) % n) {
                const cv::Point p = at(pos);
                const double d = std::abs((p.y - a.y) * dx - (p.x - a.x) * dy);
                if (d > best) {
                    best = d;
                    split = pos;
                }
            }
            keep = best * best <= eps2 * (dx * dx + dy * dy);
        }
        if (keep) {
            out.push_back(a);
        } else {
            stack.emplace_back(split, run[1]);
            stack.emplace_back(run[0], split);
        }
    }

    // 3. Clean-up: drop a vertex lying nearly on the line through its neighbours (in place,
    // walking the closed polygon once from its last vertex).
    const int count = static_cast<int>(out.size());
    int kept = count;
    auto wrap = [&](int i) { return i >= count ? 0 : i; };
    int read = count - 1;
    cv::Point s = out[static_cast<std::size_t>(read)];
    read = wrap(read + 1);
    int write = read;
    cv::Point p = out[static_cast<std::size_t>(read)];
    read = wrap(read + 1);
    for (int i = 0; i < count && kept > 2; ++i) {
        const cv::Point e = out[static_cast<std::size_t>(read)];
        read = wrap(read + 1);
        const double dx = e.x - s.x, dy = e.y - s.y;
        const double dist = std::abs((p.x - s.x) * dy - (p.y - s.y) * dx);
        const double along =
            static_cast<double>(p.x - s.x) * (e.x - p.x) + static_cast<double>(p.y - s.y) * (e.y - p.y);
        if (dist * dist <= 0.5 * eps2 * (dx * dx + dy * dy) && dx != 0 && dy != 0 && along >= 0) {
            --kept;
            out[static_cast<std::size_t>(write)] = s = e;
            write = wrap(write + 1);
            p = out[static_cast<std::size_t>(read)];
            read = wrap(read + 1);
            ++i;
            continue;
        }
        out[static_cast<std::size_t>(write)] = s = p;
        write = wrap(write + 1);
        p = e;
    }
    out.resize(static_cast<std::size_t>(kept));
}

namespace {

int sign(std::int64_t v) { return (v > 0) - (v < 0); }

// Sklansky's scan over `sorted` (indices into `pts`) from `start` towards `end` (inclusive):
// the chain of one quarter of the hull, as indices into `sorted`, in `stack`; returns its length.
int sklansky(std::span<const cv::Point> pts, const std::vector<int>& sorted, int start, int end, int* stack, int y_sign,
             int turn_sign) {
    auto pt = [&](int i) { return pts[static_cast<std::size_t>(sorted[static_cast<std::size_t>(i)])]; };
    const int step = end > start ? 1 : -1;
    if (start == end || pt(start) == pt(end)) {
        stack[0] = start;
        return 1;
    }
    int prev = start, cur = start + step, next = cur + step;
    int size = 3;
    stack[0] = prev;
    stack[1] = cur;
    stack[2] = next;
    const int after = end + step;
    while (next != after) {
        const cv::Point pc = pt(cur), pn = pt(next);
        const int by = pn.y - pc.y;
        if (sign(by) == y_sign) {
            next += step;
            stack[size - 1] = next;
            continue;
        }
        const cv::Point pp = pt(prev);
        const int ax = pc.x - pp.x, bx = pn.x - pc.x, ay = pc.y - pp.y;
        const std::int64_t turn = static_cast<std::int64_t>(ay) * bx - static_cast<std::int64_t>(ax) * by;
        if (sign(turn) == turn_sign && (ax != 0 || ay != 0)) {
            prev = cur;
            cur = next;
            next += step;
            stack[size++] = next;
        } else if (prev == start) {
            cur = next;
            stack[1] = cur;
            next += step;
            stack[2] = next;
        } else {
            stack[size - 2] = next;
            cur = prev;
            prev = stack[size - 4];
            --size;
        }
    }
    return size - 1;
}

} // namespace

PointBounds boundsOf(std::span<const cv::Point> points) {
    PointBounds b{points[0].x, points[0].x, points[0].y, points[0].y};
    for (const cv::Point& p : points) {
        b.min_x = std::min(b.min_x, p.x);
        b.max_x = std::max(b.max_x, p.x);
        b.min_y = std::min(b.min_y, p.y);
        b.max_y = std::max(b.max_y, p.y);
    }
    return b;
}

void convexHullOf(std::span<const cv::Point> points, std::vector<cv::Point>& out, HullScratch& scratch) {
    out.clear();
    const int n = static_cast<int>(points.size());
    if (n == 0) return;
    auto& sorted = scratch.sorted;
    auto& hull = scratch.hull;
    reserveFor(sorted, points.size());
    reserveFor(hull, points.size());
    reserveFor(out, points.size());
    reserveFor(scratch.stack, 2 * points.size() + 8);
    sortByXThenY(points, scratch);
    auto pt = [&](int i) { return points[static_cast<std::size_t>(sorted[static_cast<std::size_t>(i)])]; };
    int min_y = 0, max_y = 0;
    for (int i = 1; i < n; ++i) {
        if (pt(min_y).y > pt(i).y) min_y = i;
        if (pt(max_y).y < pt(i).y) max_y = i;
    }
    hull.clear();
    scratch.stack.resize(static_cast<std::size_t>(2 * n + 8));
    int* stack = scratch.stack.data();
    if (pt(0) == pt(n - 1)) {
        hull.push_back(0);
    } else {
        // Upper half: from the leftmost and the rightmost point to the lowest-y one.
        int* a = stack;
        int a_count = sklansky(points, sorted, 0, max_y, a, -1, 1);
        int* b = stack + a_count;
        int b_count = sklansky(points, sorted, n - 1, max_y, b, -1, -1);
        std::swap(a, b); // counter-clockwise
        std::swap(a_count, b_count);
        for (int i = 0; i < a_count - 1; ++i)
            hull.push_back(sorted[static_cast<std::size_t>(a[i])]);
        for (int i = b_count - 1; i > 0; --i)
            hull.push_back(sorted[static_cast<std::size_t>(b[i])]);
        const int stop = b_count > 2 ? b[1] : a_count > 2 ? a[a_count - 2] : -1;

        // Lower half.
        int* c = stack;
        int c_count = sklansky(points, sorted, 0, min_y, c, 1, -1);
        int* d = stack + c_count;
        int d_count = sklansky(points, sorted, n - 1, min_y, d, 1, 1);
        if (stop >= 0) {
            const int check = c_count > 2 ? c[1] : c_count + d_count > 2 ? d[2 - c_count] : -1;
            if (check == stop || (check >= 0 && pt(check) == pt(stop))) {
                // All points on one line: the lower half mirrors the upper one.
                c_count = std::min(c_count, 2);
                d_count = std::min(d_count, 2);
            }
        }
        for (int i = 0; i < c_count - 1; ++i)
            hull.push_back(sorted[static_cast<std::size_t>(c[i])]);
        for (int i = d_count - 1; i > 0; --i)
            hull.push_back(sorted[static_cast<std::size_t>(d[i])]);

        // Turn the cycle so that the input indices run in one direction where they can.
        const int m = static_cast<int>(hull.size());
        if (m >= 3) {
            auto h = [&](int i) { return hull[static_cast<std::size_t>(i)]; };
            int lo = 0, hi = 0, rises = 0;
            for (int i = 1; i < m; ++i) {
                rises += h(i - 1) < h(i) ? 1 : 0;
                if (rises > 1 && rises <= i - 2) break;
                if (h(i) < h(lo)) lo = i;
                if (h(i) > h(hi)) hi = i;
            }
            const int gap = std::abs(hi - lo);
            if ((gap == 1 || gap == m - 1) && (rises <= 1 || rises >= m - 2)) {
                const bool ascending = (hi + 1) % m == lo;
                const int first = ascending ? lo : hi;
                if (first > 0) {
                    int i = 0;
                    for (int j = first; i < m; ++i) {
                        const int here = stack[i] = h(j);
                        const int next_j = j + 1 < m ? j + 1 : 0;
                        if (i < m - 1 && ascending != (here < h(next_j))) break;
                        j = next_j;
                    }
                    if (i == m) std::copy(stack, stack + m, hull.begin());
                }
            }
        }
    }
    for (int i : hull)
        out.push_back(points[static_cast<std::size_t>(i)]);
}

} // namespace fima::geometry
