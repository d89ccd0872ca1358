#include "core/detect/contours.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>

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

// The first k in [K, Last) whose direction k & 7 holds a foreground neighbour of *mid (a
// counter-clockwise search), else Last, unexamined (the pixel come from: foreground). The
// directions are unrolled into constant offsets from three row pointers: two instructions a
// neighbour, where a loop spends nine.
template <int K, int Last, typename Label>
int searchFrom(const Label* up, const Label* mid, const Label* down) {
    if constexpr (K == Last) {
        return K;
    } else {
        constexpr std::size_t d = K & 7;
        const Label* row = kDy[d] < 0 ? up : (kDy[d] > 0 ? down : mid);
        if (row[kDx[d]] != 0) return K;
        return searchFrom<K + 1, Last, Label>(up, mid, down);
    }
}

// Suzuki's step 3.3 at the label image's pixel *p, come from its neighbour in direction `back`
// (foreground): the k in (back, back + 8] of the first foreground neighbour counter-clockwise
// from back + 1; its direction is k & 7, and k > 8 where the search passed the east neighbour as
// background (step 3.4). back + 8 is the pixel come from.
template <typename Label>
int searchCounterClockwise(const Label* p, int stride, int back) {
    const Label* up = p - stride;
    const Label* down = p + stride;
    switch (back) {
    case 0:
        return searchFrom<1, 8, Label>(up, p, down);
    case 1:
        return searchFrom<2, 9, Label>(up, p, down);
    case 2:
        return searchFrom<3, 10, Label>(up, p, down);
    case 3:
        return searchFrom<4, 11, Label>(up, p, down);
    case 4:
        return searchFrom<5, 12, Label>(up, p, down);
    case 5:
        return searchFrom<6, 13, Label>(up, p, down);
    case 6:
        return searchFrom<7, 14, Label>(up, p, down);
    default:
        return searchFrom<8, 15, Label>(up, p, down);
    }
}

// Follows the border starting at `start` (Suzuki's steps 3.1-3.5) and appends its points, kept
// where the chain changes direction (CHAIN_APPROX_SIMPLE), in unpadded image coordinates.
template <typename Label>
void followBorder(std::vector<Label>& lab, int stride, int start, bool hole, int label, std::vector<cv::Point>& out) {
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
        lab[static_cast<std::size_t>(start)] = static_cast<Label>(-label);
        out.push_back(pt);
        return;
    }
    int i3 = start;
    int prev_s = s ^ 4;
    for (;;) {
        // 3.3: counter-clockwise from the previous pixel (direction s), the next foreground
        // neighbour.
        const int k = searchCounterClockwise(lab.data() + i3, stride, s);
        s = k & 7;
        const int i4 = i3 + delta[static_cast<std::size_t>(s)];
        // 3.4: the east neighbour was examined as background on the way (k passed 8).
        Label& here = lab[static_cast<std::size_t>(i3)];
        if (k > 8) {
            here = static_cast<Label>(-label);
        } else if (here == 1) {
            here = static_cast<Label>(label);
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

// The row's pixels, one bit each (pixel x is bit x % 64 of word x / 64), set where nonzero.
void packRow(const uchar* bin, int w, std::vector<std::uint64_t>& words) {
    words.assign(static_cast<std::size_t>(w + 63) / 64, 0);
    int x = 0;
    for (; x + 8 <= w; x += 8) {
        std::uint64_t v = 0;
        std::memcpy(&v, bin + x, sizeof v);
        std::uint64_t byte = 0;
        if constexpr (std::endian::native == std::endian::little) {
            // Byte i's high bit (8i + 7, shifted to 8i) lands in bit 56 + i of the product; no
            // two partial products meet in those bits.
            byte = ((nonZeroBytes(v) >> 7) * 0x0102040810204080ULL) >> 56;
        } else {
            for (int i = 0; i < 8; ++i)
                byte |= (bin[x + i] != 0 ? 1ULL : 0ULL) << i;
        }
        words[static_cast<std::size_t>(x / 64)] |= byte << (x % 64);
    }
    for (; x < w; ++x) {
        if (bin[x] != 0) words[static_cast<std::size_t>(x / 64)] |= 1ULL << (x % 64);
    }
}

// Where the row turns from background to foreground or back: bit x set where pixel x differs
// from pixel x - 1 (left of the row is background), x < w; from the packed row, in place.
void markTransitions(std::vector<std::uint64_t>& words, int w) {
    std::uint64_t carry = 0; // the previous word's last pixel
    for (auto& word : words) {
        const std::uint64_t pixels = word;
        word = pixels ^ (pixels << 1 | carry);
        carry = pixels >> 63;
    }
    const auto tail = static_cast<unsigned>(w) % 64U; // pixels in the last word, 0: all 64
    if (tail != 0) words.back() &= (1ULL << tail) - 1;
}

// Suzuki's steps 1-3 over the whole image, labels of type Label: false, with the tree's records
// incomplete, where the borders outnumber the labels Label holds.
template <typename Label>
bool traceBorders(const cv::Mat& binary, ContourTree& tree, std::vector<Label>& lab) {
    const int w = binary.cols, h = binary.rows, stride = w + 2;
    const auto most = static_cast<std::size_t>(std::numeric_limits<Label>::max()) - 2; // labelOf(id) <= max
    // Every label written once: the zero frame and each row (resize keeps the old values, which
    // are all overwritten).
    lab.resize(static_cast<std::size_t>(stride) * static_cast<std::size_t>(h + 2));
    std::fill_n(lab.begin(), stride, 0);
    std::fill_n(lab.end() - stride, stride, 0);
    for (int y = 0; y < h; ++y) {
        const uchar* src = binary.ptr<uchar>(y);
        Label* dst = lab.data() + static_cast<std::size_t>(y + 1) * static_cast<std::size_t>(stride);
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
    // background on its east, to background: a hole), so the scan jumps from turn to turn (a
    // row's turns are found first, 64 pixels a word). The border last met on the row (Suzuki's
    // LNBD) is then the foreground run's end before a background run, or, for a hole that starts
    // at a run's end, the nearest labelled pixel of that run (its first pixel always is: it met
    // background on its west).
    for (int y = 1; y <= h; ++y) {
        const int row = y * stride;
        const uchar* bin = binary.ptr<uchar>(y - 1);
        int run_end = row;   // the last foreground run's end (column 0: the frame)
        int run_begin = row; // the current foreground run's first pixel
        auto& turns = tree.row_turns;
        packRow(bin, w, turns);
        markTransitions(turns, w);
        for (std::size_t word = 0; word < turns.size(); ++word) {
            for (std::uint64_t left_turns = turns[word]; left_turns != 0; left_turns &= left_turns - 1) {
                const int bx = static_cast<int>(word) * 64 + std::countr_zero(left_turns);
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
                if (tree.parent.size() > most) return false;
                const int id = static_cast<int>(tree.parent.size());
                tree.parent.push_back(parent);
                tree.is_hole.push_back(hole ? 1 : 0);
                tree.traced_first.push_back(static_cast<int>(tree.points.size()));
                followBorder(lab, stride, start, hole, labelOf(id), tree.points);
                tree.traced_count.push_back(static_cast<int>(tree.points.size()) - tree.traced_first.back());
            }
        }
    }
    return true;
}

} // namespace

void findContourTree(const cv::Mat& binary, ContourTree& tree) {
    CV_Assert(binary.type() == CV_8UC1);
    // 16-bit labels (half the memory the detector's other stages push out of the cache) while
    // the borders fit them, 32-bit ones for an image with more than 32,765.
    if (!traceBorders(binary, tree, tree.labels16)) (void)traceBorders(binary, tree, tree.labels);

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
