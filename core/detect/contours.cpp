#include "core/detect/contours.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>
#include <cstdlib>
#include <cstring>

namespace fima::detect {
namespace {

// Freeman directions, counter-clockwise on screen (y down): E, NE, N, NW, W, SW, S, SE.
constexpr std::array<int, 8> kDx{1, 1, 0, -1, -1, -1, 0, 1};
constexpr std::array<int, 8> kDy{0, -1, -1, -1, 0, 1, 1, 1};

// Label image values: 0 background, 1 foreground not yet on a border, +-(id + 2) the border `id`
// passes here (negative where its east neighbour was examined as background: Suzuki's -NBD).
constexpr int labelOf(int id) { return id + 2; }

// vector::assign with headroom: a count a little above the last frame's does not reallocate
// (assign alone would allocate exactly `n` every time the count reaches a new high).
void assignGrowing(std::vector<int>& v, std::size_t n, int value) {
    if (v.capacity() < n) v.reserve(n + n / 2 + 64);
    v.assign(n, value);
}

// Room for half as much again as this frame needed: the next frame's counts (noise moves them
// by a few percent) fit without reallocation.
template <typename Vector>
void keepHeadroom(Vector& v) {
    if (v.capacity() < v.size() + v.size() / 2) v.reserve(2 * v.size() + 64);
}

// Follows the border starting at `start` (Suzuki's steps 3.1-3.5) and appends its points, kept
// where the chain changes direction (CHAIN_APPROX_SIMPLE), in unpadded image coordinates.
void followBorder(std::vector<int>& lab, int stride, int start, bool hole, int label, std::vector<cv::Point>& out) {
    std::array<int, 8> delta{};
    for (std::size_t d = 0; d < 8; ++d)
        delta[d] = kDy[d] * stride + kDx[d];
    cv::Point pt(start % stride - 1, start / stride - 1);

    // 3.1: clockwise from the background neighbour that started the border, the first foreground.
    const int from = hole ? 0 : 4;
    int s = from;
    int i1 = start;
    do {
        s = (s + 7) & 7;
        i1 = start + delta[static_cast<std::size_t>(s)];
    } while (lab[static_cast<std::size_t>(i1)] == 0 && s != from);
    if (s == from) { // an isolated pixel
        lab[static_cast<std::size_t>(start)] = -label;
        out.push_back(pt);
        return;
    }
    int i3 = start;
    int prev_s = s ^ 4;
    for (;;) {
        // 3.3: counter-clockwise from the previous pixel, the next foreground neighbour.
        const int back = s;
        int i4 = i3;
        int k = back + 1;
        for (; k <= back + 8; ++k) {
            i4 = i3 + delta[static_cast<std::size_t>(k & 7)];
            if (lab[static_cast<std::size_t>(i4)] != 0) break;
        }
        s = k & 7;
        // 3.4: the east neighbour was examined as background on the way (k passed 8).
        int& here = lab[static_cast<std::size_t>(i3)];
        if (k > 8) {
            here = -label;
        } else if (here == 1) {
            here = label;
        }
        if (s != prev_s) {
            out.push_back(pt);
            prev_s = s;
        }
        pt.x += kDx[static_cast<std::size_t>(s)];
        pt.y += kDy[static_cast<std::size_t>(s)];
        // 3.5: back at the start, about to leave it the way the border began.
        if (i4 == start && i3 == i1) break;
        i3 = i4;
        s = (s + 4) & 7;
    }
}

// The high bit of each byte of `v` that is not zero.
constexpr std::uint64_t nonZeroBytes(std::uint64_t v) {
    constexpr std::uint64_t low7 = 0x7F7F7F7F7F7F7F7FULL;
    return (((v & low7) + low7) | v) & ~low7;
}

// The first x in [x, w) where the binary row turns from background to foreground or back
// (bin[x] != 0 and bin[x - 1] != 0 differ; left of the row is background), or w: eight pixels
// at a time.
int nextTransition(const uchar* bin, int x, int w) {
    if (x == 0) {
        if (w > 0 && bin[0] != 0) return 0;
        x = 1;
    }
    for (; x + 8 <= w; x += 8) {
        std::uint64_t here = 0, left = 0;
        std::memcpy(&here, bin + x, sizeof here);
        std::memcpy(&left, bin + x - 1, sizeof left);
        const std::uint64_t differ = nonZeroBytes(here) ^ nonZeroBytes(left);
        if (differ != 0) {
            const int byte = std::endian::native == std::endian::little ? std::countr_zero(differ) / 8
                                                                        : std::countl_zero(differ) / 8;
            return x + byte;
        }
    }
    for (; x < w; ++x) {
        if ((bin[x] != 0) != (bin[x - 1] != 0)) return x;
    }
    return w;
}

} // namespace

void findContourTree(const cv::Mat& binary, ContourTree& tree) {
    CV_Assert(binary.type() == CV_8UC1);
    const int w = binary.cols, h = binary.rows, stride = w + 2;
    auto& lab = tree.labels;
    // Every label written once: the zero frame and each row (resize keeps the old values, which
    // are all overwritten).
    lab.resize(static_cast<std::size_t>(stride) * static_cast<std::size_t>(h + 2));
    std::fill_n(lab.begin(), stride, 0);
    std::fill_n(lab.end() - stride, stride, 0);
    for (int y = 0; y < h; ++y) {
        const uchar* src = binary.ptr<uchar>(y);
        int* dst = lab.data() + static_cast<std::size_t>(y + 1) * static_cast<std::size_t>(stride);
        dst[0] = 0;
        dst[w + 1] = 0;
        for (int x = 0; x < w; ++x)
            dst[x + 1] = src[x] != 0 ? 1 : 0;
    }
    tree.points.clear();
    tree.parent.clear();
    tree.is_hole.clear();
    tree.traced_first.clear();
    tree.traced_count.clear();

    // Raster scan (Suzuki's step 1). A border starts only where the binary row turns (background
    // to an unlabelled foreground pixel: an outer border; a foreground pixel not yet left as
    // background on its east, to background: a hole), so the scan jumps from turn to turn. The
    // border last met on the row (Suzuki's LNBD) is then the foreground run's end before a
    // background run, or, for a hole that starts at a run's end, the nearest labelled pixel of
    // that run (its first pixel always is: it met background on its west).
    for (int y = 1; y <= h; ++y) {
        const int row = y * stride;
        const uchar* bin = binary.ptr<uchar>(y - 1);
        int run_end = row;   // the last foreground run's end (column 0: the frame)
        int run_begin = row; // the current foreground run's first pixel
        for (int bx = nextTransition(bin, 0, w); bx < w; bx = nextTransition(bin, bx + 1, w)) {
            const int at = row + bx + 1;
            const int p = lab[static_cast<std::size_t>(at)];
            const int left = lab[static_cast<std::size_t>(at - 1)];
            int start = 0, lnbd = 0;
            bool hole = false;
            if (p != 0) { // into a foreground run
                run_begin = at;
                if (p != 1) continue; // its border is traced already
                start = at;
                lnbd = run_end;
            } else { // out of one into background
                run_end = at - 1;
                if (left < 1) continue; // its east was examined as background already
                hole = true;
                start = at - 1;
                lnbd = start;
                if (left == 1) {
                    while (lnbd > run_begin && std::abs(lab[static_cast<std::size_t>(lnbd)]) < 2)
                        --lnbd;
                }
            }
            // Step 2: the parent from the border last met (Suzuki's Table 1; the frame is a hole).
            int parent = -1;
            if (lnbd % stride != 0) {
                const int last = std::abs(lab[static_cast<std::size_t>(lnbd)]) - 2;
                const bool last_hole = tree.is_hole[static_cast<std::size_t>(last)] != 0;
                parent = last_hole == hole ? tree.parent[static_cast<std::size_t>(last)] : last;
            }
            const int id = static_cast<int>(tree.parent.size());
            tree.parent.push_back(parent);
            tree.is_hole.push_back(hole ? 1 : 0);
            tree.traced_first.push_back(static_cast<int>(tree.points.size()));
            followBorder(lab, stride, start, hole, labelOf(id), tree.points);
            tree.traced_count.push_back(static_cast<int>(tree.points.size()) - tree.traced_first.back());
        }
    }

    // OpenCV's order: each border becomes the first child of its parent (so siblings run newest
    // first), and the tree is listed depth first, parents before children.
    const std::size_t n = tree.parent.size();
    assignGrowing(tree.first_child, n, -1);
    assignGrowing(tree.next_sibling, n, -1);
    assignGrowing(tree.prev_sibling, n, -1);
    int roots = -1;
    for (std::size_t c = 0; c < n; ++c) {
        const int p = tree.parent[c];
        int& head = p < 0 ? roots : tree.first_child[static_cast<std::size_t>(p)];
        tree.next_sibling[c] = head;
        if (head >= 0) tree.prev_sibling[static_cast<std::size_t>(head)] = static_cast<int>(c);
        head = static_cast<int>(c);
    }
    tree.order.clear();
    assignGrowing(tree.rank, n, -1);
    for (int c = roots; c >= 0;) {
        tree.rank[static_cast<std::size_t>(c)] = static_cast<int>(tree.order.size());
        tree.order.push_back(c);
        if (tree.first_child[static_cast<std::size_t>(c)] >= 0) {
            c = tree.first_child[static_cast<std::size_t>(c)];
            continue;
        }
        while (c >= 0 && tree.next_sibling[static_cast<std::size_t>(c)] < 0)
            c = tree.parent[static_cast<std::size_t>(c)];
        if (c >= 0) c = tree.next_sibling[static_cast<std::size_t>(c)];
    }
    auto rankOf = [&](int c) { return c < 0 ? -1 : tree.rank[static_cast<std::size_t>(c)]; };
    tree.first.resize(n);
    tree.count.resize(n);
    tree.hierarchy.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
        const auto c = static_cast<std::size_t>(tree.order[i]);
        tree.first[i] = tree.traced_first[c];
        tree.count[i] = tree.traced_count[c];
        tree.hierarchy[i] = cv::Vec4i(rankOf(tree.next_sibling[c]), rankOf(tree.prev_sibling[c]),
                                      rankOf(tree.first_child[c]), rankOf(tree.parent[c]));
    }
    keepHeadroom(tree.points);
    for (auto* v : {&tree.first, &tree.count, &tree.parent, &tree.order, &tree.traced_first, &tree.traced_count})
        keepHeadroom(*v);
    keepHeadroom(tree.is_hole);
    keepHeadroom(tree.hierarchy);
}

} // namespace fima::detect
