#include "core/detect/dah/pattern_combiner.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <string_view>

#include "core/detect/dah/dah_layout.hpp"
#include "core/detect/dah/marker_registry.hpp"
#include "core/detect/workspace.hpp"
#include "core/geometry/quad.hpp"
#include "core/geometry/warp.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"

namespace fima::detect {
namespace {

cv::Point2f project(const cv::Matx33d& h, cv::Point2f p) {
    const cv::Vec3d v = h * cv::Vec3d(p.x, p.y, 1);
    return {static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2])};
}

// Similarity taking points to mean 0 and mean distance sqrt(2) (Hartley's normalisation).
cv::Matx33d normalising(const cv::Point2f* p, int n) {
    double cx = 0, cy = 0;
    for (int i = 0; i < n; ++i) {
        cx += p[i].x;
        cy += p[i].y;
    }
    cx /= n;
    cy /= n;
    double d = 0;
    for (int i = 0; i < n; ++i)
        d += std::hypot(p[i].x - cx, p[i].y - cy);
    const double s = d > 0 ? std::sqrt(2.0) * n / d : 1.0;
    return {s, 0, -s * cx, 0, s, -s * cy, 0, 0, 1};
}

} // namespace

namespace {

using Vec8 = cv::Matx<double, 8, 1>;
using Mat8 = cv::Matx<double, 8, 8>;

// The normal equations' terms of one point's two rows, r_u = (a0, a1, a2, 0, 0, 0, a3, a4) with
// residual e_u and r_v = (0, 0, 0, b0, b1, b2, b3, b4) with e_v: r r^T into the upper triangle of
// `ata` (the zeros skipped), r e into `atb`.
void addRows(Mat8& ata, Vec8& atb, const std::array<double, 5>& a, double eu, const std::array<double, 5>& b,
             double ev) {
    constexpr std::array<int, 5> cols_u{0, 1, 2, 6, 7}, cols_v{3, 4, 5, 6, 7};
    for (std::size_t i = 0; i < 5; ++i) {
        for (std::size_t j = i; j < 5; ++j) {
            ata(cols_u[i], cols_u[j]) += a[i] * a[j];
            ata(cols_v[i], cols_v[j]) += b[i] * b[j];
        }
        atb(cols_u[i]) += a[i] * eu;
        atb(cols_v[i]) += b[i] * ev;
    }
}

// The lower triangle from the upper.
void mirrorUpper(Mat8& m) {
    for (int i = 1; i < 8; ++i)
        for (int j = 0; j < i; ++j)
            m(i, j) = m(j, i);
}

} // namespace

cv::Matx33d fitHomography(const cv::Point2f* world, const cv::Point2f* image, int n) {
    if (n == 4) {
        return geometry::perspectiveTransform({world[0], world[1], world[2], world[3]},
                                              {image[0], image[1], image[2], image[3]});
    }
    if (n < 4) return cv::Matx33d::eye();
    const cv::Matx33d tw = normalising(world, n), ti = normalising(image, n);
    constexpr int kMaxPoints = 16;
    std::array<cv::Vec2d, kMaxPoints> w{}, m{};
    n = std::min(n, kMaxPoints);
    for (int i = 0; i < n; ++i) {
        w[static_cast<std::size_t>(i)] = {tw(0, 0) * world[i].x + tw(0, 2), tw(1, 1) * world[i].y + tw(1, 2)};
        m[static_cast<std::size_t>(i)] = {ti(0, 0) * image[i].x + ti(0, 2), ti(1, 1) * image[i].y + ti(1, 2)};
    }
    // Linear fit with h8 = 1 (normal equations), then Gauss-Newton on the reprojection error.
    Mat8 ata = Mat8::zeros();
    Vec8 atb = Vec8::zeros();
    for (int i = 0; i < n; ++i) {
        const double x = w[static_cast<std::size_t>(i)][0], y = w[static_cast<std::size_t>(i)][1];
        const double u = m[static_cast<std::size_t>(i)][0], v = m[static_cast<std::size_t>(i)][1];
        addRows(ata, atb, {x, y, 1, -x * u, -y * u}, u, {x, y, 1, -x * v, -y * v}, v);
    }
    mirrorUpper(ata);
    Vec8 h;
    if (!cv::solve(ata, atb, h, cv::DECOMP_LU)) return cv::Matx33d::eye();
    for (int iter = 0; iter < 10; ++iter) {
        Mat8 jtj = Mat8::zeros();
        Vec8 jtr = Vec8::zeros();
        for (int i = 0; i < n; ++i) {
            const double x = w[static_cast<std::size_t>(i)][0], y = w[static_cast<std::size_t>(i)][1];
            const double d = h(6) * x + h(7) * y + 1;
            if (std::abs(d) < 1e-12) return cv::Matx33d::eye();
            const double u = (h(0) * x + h(1) * y + h(2)) / d, v = (h(3) * x + h(4) * y + h(5)) / d;
            const double eu = u - m[static_cast<std::size_t>(i)][0], ev = v - m[static_cast<std::size_t>(i)][1];
            addRows(jtj, jtr, {x / d, y / d, 1 / d, -u * x / d, -u * y / d}, eu,
                    {x / d, y / d, 1 / d, -v * x / d, -v * y / d}, ev);
        }
        mirrorUpper(jtj);
        Vec8 step;
        if (!cv::solve(jtj, jtr, step, cv::DECOMP_LU)) break;
        h -= step;
        if (cv::norm(step) < 1e-12) break;
    }
    const cv::Matx33d hn(h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), 1.0);
    cv::Matx33d out = ti.inv() * hn * tw;
    if (std::abs(out(2, 2)) > 1e-15) out *= 1.0 / out(2, 2);
    return out;
}

namespace {

using CellQuad = std::array<cv::Point2f, 4>;

// One sub-marker of a pattern: where the layout puts it (grid units) and where it was seen.
struct Part {
    bool present = false;
    CellQuad cell;
    Corners corners;
};
using Parts = std::array<Part, 4>; // in SubMarker bit order: TL DM, TR ArUco, BR DM, BL ArUco

struct Points {
    std::array<cv::Point2f, 16> world, image;
    int n = 0;
};

// The corners of every present part but `skip`.
Points pointsWithout(const Parts& parts, int skip) {
    Points pts;
    for (int k = 0; k < 4; ++k) {
        const Part& part = parts[static_cast<std::size_t>(k)];
        if (k == skip || !part.present) continue;
        for (std::size_t c = 0; c < 4; ++c) {
            pts.world[static_cast<std::size_t>(pts.n)] = part.cell[c];
            pts.image[static_cast<std::size_t>(pts.n)] = part.corners[c];
            ++pts.n;
        }
    }
    return pts;
}

double rmsOf(const cv::Matx33d& h, const Part& part) {
    double sq = 0;
    for (std::size_t c = 0; c < 4; ++c) {
        const cv::Point2f d = project(h, part.cell[c]) - part.corners[c];
        sq += d.dot(d);
    }
    return std::sqrt(sq / 4);
}

// The layout homography fitted to every present part: the pattern's outer corners and the RMS of
// the fit into `p`.
// The RMS, px, of `pts` against the homography `fit`.
double rmsOfFit(const cv::Matx33d& fit, const Points& pts) {
    double sq = 0;
    for (int c = 0; c < pts.n; ++c) {
        const cv::Point2f d =
            project(fit, pts.world[static_cast<std::size_t>(c)]) - pts.image[static_cast<std::size_t>(c)];
        sq += d.dot(d);
    }
    return std::sqrt(sq / static_cast<double>(pts.n));
}

void fitLayout(const Parts& parts, PatternDetection& p) {
    const Points pts = pointsWithout(parts, -1);
    const cv::Matx33d fit = fitHomography(pts.world.data(), pts.image.data(), pts.n);
    p.layout_rms_px = rmsOfFit(fit, pts);
    const auto outer = dahOuterCorners();
    for (std::size_t c = 0; c < 4; ++c)
        p.outer[c] = project(fit, outer[c]);
}

// The layout fit of `parts` without the one corner (of the 4n present) whose removal fits the
// rest best, where that leaves at least 7: the corner an occluder pulled off its square while
// the marker's bits still decoded. Sets the outer corners and RMS of `p` from the rest; returns
// the corner dropped (index among the present corners), or -1 if none was.
int fitLayoutWithoutWorstCorner(const Parts& parts, PatternDetection& p) {
    const Points all = pointsWithout(parts, -1);
    if (all.n < 8) {
        fitLayout(parts, p);
        return -1;
    }
    double best = std::numeric_limits<double>::infinity();
    int best_skip = -1;
    cv::Matx33d best_fit;
    Points rest;
    for (int skip = 0; skip < all.n; ++skip) {
        rest.n = 0;
        for (int c = 0; c < all.n; ++c) {
            if (c == skip) continue;
            rest.world[static_cast<std::size_t>(rest.n)] = all.world[static_cast<std::size_t>(c)];
            rest.image[static_cast<std::size_t>(rest.n)] = all.image[static_cast<std::size_t>(c)];
            ++rest.n;
        }
        const cv::Matx33d fit = fitHomography(rest.world.data(), rest.image.data(), rest.n);
        const double rms = rmsOfFit(fit, rest);
        if (rms < best) {
            best = rms;
            best_skip = skip;
            best_fit = fit;
        }
    }
    p.layout_rms_px = best;
    const auto outer = dahOuterCorners();
    for (std::size_t c = 0; c < 4; ++c)
        p.outer[c] = project(best_fit, outer[c]);
    return best_skip;
}

// The layout as one seen sub-marker places it: where the other cells' centres must lie.
struct Anchor {
    cv::Matx33d h; // grid units -> image
    double cell_px = 0;
    double tolerance = 0.3; // cell sides

    [[nodiscard]] bool near(const Corners& found, const CellQuad& cell) const {
        const cv::Point2f want = project(h, (cell[0] + cell[2]) * 0.5F);
        return cv::norm(geometry::quadCentre(found) - want) < tolerance * cell_px;
    }
};
Anchor anchorOn(const CellQuad& cell, const Corners& seen, double tolerance) {
    return {geometry::perspectiveTransform(cell, seen), geometry::quadMeanSide(seen), tolerance};
}

// A DAH region's cell from its prefix: true top left, false bottom right, nullopt not a DAH region.
std::optional<bool> topLeftByPrefix(const DataMatrixDetection& d) {
    if (!d.has_box || d.text.size() < 2) return std::nullopt;
    if (d.text[0] == marker::dah::kTopLeftPrefix) return true;
    if (d.text[0] == marker::dah::kBottomRightPrefix) return false;
    return std::nullopt;
}

// The three read paths over one frame's decoded sub-markers. Each detection joins one pattern at most.
class Combiner {
  public:
    Combiner(const std::vector<DataMatrixDetection>& dms, const std::vector<ArucoDetection>& arucos,
             const DetectorOptions& options, double tolerance, CombinerScratch& scratch,
             std::vector<PatternDetection>& patterns)
        : dms_(dms), arucos_(arucos), options_(options), tolerance_(tolerance), scratch_(scratch), patterns_(patterns) {
        scratch_.dm_used.resize(dms.size()); // (resize grows geometrically; assign would allocate exactly)
        scratch_.aruco_used.resize(arucos.size());
        std::fill(scratch_.dm_used.begin(), scratch_.dm_used.end(), 0);
        std::fill(scratch_.aruco_used.begin(), scratch_.aruco_used.end(), 0);
    }

    // The paper's Algorithm 1 anchored on dms[i]: its friend and the ArUco markers whose ids the
    // payload maps to, where the anchor's homography puts them. Without an ArUco, a pattern only
    // where `alone` allows it (the dmbox read).
    void fromDataMatrix(std::size_t i, bool alone);

    // The ids+registry read anchored on arucos[k] as the top-right marker.
    void fromIds(std::size_t k, const MarkerRegistry& registry);

  private:
    // A record of an earlier frame where there is one (its strings keep their capacity), its ArUco
    // markers cleared; its Data Matrix records are set or released with setDm().
    PatternDetection& freshRecord() {
        if (scratch_.pool.empty()) scratch_.pool.emplace_back();
        PatternDetection& p = scratch_.pool.back();
        p.found = 0;
        p.aruco_top_right.reset();
        p.aruco_bottom_left.reset();
        p.layout_rms_px = 0;
        return p;
    }
    // `dm` into `slot`, or (null) the slot released, its record kept for its strings' capacity.
    void setDm(std::optional<DataMatrixDetection>& slot, const DataMatrixDetection* dm) {
        auto& spare = scratch_.spare_dms;
        if (!dm) {
            if (slot) spare.push_back(std::move(*slot));
            slot.reset();
            return;
        }
        if (!slot) {
            if (spare.empty()) {
                slot.emplace();
            } else {
                slot.emplace(std::move(spare.back()));
                spare.pop_back();
            }
        }
        *slot = *dm; // copy-assigned: the strings keep their capacity
    }
    // Moves the record freshRecord() gave out to the output.
    void publish() {
        patterns_.push_back(std::move(scratch_.pool.back()));
        scratch_.pool.pop_back();
    }
    // Is an ArUco decoded where `view` puts one of the pattern's ArUco cells, with an id the
    // payload does not map to there? (A wrong K, or a Data Matrix that is not this print's.)
    [[nodiscard]] bool arucoDisagrees(const Anchor& view, const marker::MarkerIds& ids) const;
    // Is a DAH Data Matrix decoded where `view` puts a Data Matrix cell, other than `payload`'s own?
    [[nodiscard]] bool dataMatrixDisagrees(const Anchor& view, std::string_view payload) const;

    const std::vector<DataMatrixDetection>& dms_;
    const std::vector<ArucoDetection>& arucos_;
    const DetectorOptions& options_;
    double tolerance_;
    CombinerScratch& scratch_;
    std::vector<PatternDetection>& patterns_;
    const CellQuad tl_cell_ = dahCellCorners(DahCell::TopLeft), tr_cell_ = dahCellCorners(DahCell::TopRight),
                   br_cell_ = dahCellCorners(DahCell::BottomRight), bl_cell_ = dahCellCorners(DahCell::BottomLeft);
};

bool Combiner::arucoDisagrees(const Anchor& view, const marker::MarkerIds& ids) const {
    return std::any_of(arucos_.begin(), arucos_.end(), [&](const ArucoDetection& a) {
        return (a.id != ids.top_right && view.near(a.corners, tr_cell_)) ||
               (a.id != ids.bottom_left && view.near(a.corners, bl_cell_));
    });
}

bool Combiner::dataMatrixDisagrees(const Anchor& view, std::string_view payload) const {
    return std::any_of(dms_.begin(), dms_.end(), [&](const DataMatrixDetection& d) {
        const auto top_left = topLeftByPrefix(d);
        if (!top_left) return false;
        const bool at_tl = view.near(d.box, tl_cell_), at_br = view.near(d.box, br_cell_);
        if (!at_tl && !at_br) return false;
        return at_tl != *top_left || std::string_view(d.text).substr(1) != payload;
    });
}

void Combiner::fromDataMatrix(std::size_t i, bool alone) {
    auto& dm_used = scratch_.dm_used;
    auto& aruco_used = scratch_.aruco_used;
    const auto& anchor = dms_[i];
    const auto anchor_is_tl = topLeftByPrefix(anchor);
    if (dm_used[i] != 0 || !anchor_is_tl) return;
    const std::string_view payload = std::string_view(anchor.text).substr(1);
    const auto ids = marker::markerIds(payload, options_.id_count);
    if (!ids) return;
    const Anchor view = anchorOn(*anchor_is_tl ? tl_cell_ : br_cell_, anchor.box, tolerance_);

    constexpr std::size_t kNone = static_cast<std::size_t>(-1);
    std::size_t tr = kNone, bl = kNone;
    for (std::size_t k = 0; k < arucos_.size() && (tr == kNone || bl == kNone); ++k) {
        if (aruco_used[k] != 0) continue;
        const auto& a = arucos_[k];
        if (tr == kNone && a.id == ids->top_right && view.near(a.corners, tr_cell_)) {
            tr = k;
        } else if (bl == kNone && a.id == ids->bottom_left && view.near(a.corners, bl_cell_)) {
            bl = k;
        }
    }
    const bool with_aruco = tr != kNone || bl != kNone;
    if (!with_aruco) {
        // The dmbox read: the payload is the Data Matrix's own (Reed-Solomon checked); refused
        // where it is no payload a generator can print, or an ArUco of the layout says otherwise.
        if (!alone || !marker::validatePayload(payload) || arucoDisagrees(view, *ids)) return;
    }

    PatternDetection& p = freshRecord();
    p.payload.assign(payload);
    p.read_by = with_aruco ? ReadBy::DataMatrix : ReadBy::DataMatrixBox;
    p.id_top_right = ids->top_right;
    p.id_bottom_left = ids->bottom_left;
    if (tr != kNone) p.aruco_top_right = arucos_[tr];
    if (bl != kNone) p.aruco_bottom_left = arucos_[bl];
    bool has_tl = *anchor_is_tl, has_br = !*anchor_is_tl;
    const DataMatrixDetection* friend_dm = nullptr;
    for (std::size_t j = 0; j < dms_.size(); ++j) {
        const auto friend_is_tl = topLeftByPrefix(dms_[j]);
        if (j == i || dm_used[j] != 0 || !friend_is_tl || *friend_is_tl == *anchor_is_tl ||
            std::string_view(dms_[j].text).substr(1) != payload ||
            !view.near(dms_[j].box, *friend_is_tl ? tl_cell_ : br_cell_)) {
            continue;
        }
        friend_dm = &dms_[j];
        (*anchor_is_tl ? has_br : has_tl) = true;
        dm_used[j] = 1;
        break;
    }
    dm_used[i] = 1;
    if (tr != kNone) aruco_used[tr] = 1;
    if (bl != kNone) aruco_used[bl] = 1;
    const DataMatrixDetection* tl_dm = *anchor_is_tl ? &anchor : friend_dm;
    const DataMatrixDetection* br_dm = *anchor_is_tl ? friend_dm : &anchor;

    // A sub-marker whose corners disagree with the others' (an occluder pulled an edge) is
    // dropped when three or more are found; the outer corners come from the rest.
    auto parts = [&] {
        return Parts{
            Part{has_tl, tl_cell_, has_tl ? tl_dm->box : Corners{}},
            Part{p.aruco_top_right.has_value(), tr_cell_, p.aruco_top_right ? p.aruco_top_right->corners : Corners{}},
            Part{has_br, br_cell_, has_br ? br_dm->box : Corners{}},
            Part{p.aruco_bottom_left.has_value(), bl_cell_,
                 p.aruco_bottom_left ? p.aruco_bottom_left->corners : Corners{}}};
    };
    auto all = parts();
    const int present =
        static_cast<int>(std::count_if(all.begin(), all.end(), [](const Part& x) { return x.present; }));
    if (present >= 3) {
        int worst = -1;
        double worst_rms = std::max(1.5, 0.03 * view.cell_px);
        for (int k = 0; k < 4; ++k) {
            if (!all[static_cast<std::size_t>(k)].present) continue;
            const Points pts = pointsWithout(all, k);
            const double r =
                rmsOf(fitHomography(pts.world.data(), pts.image.data(), pts.n), all[static_cast<std::size_t>(k)]);
            if (r > worst_rms) {
                worst_rms = r;
                worst = k;
            }
        }
        // Never drop the anchor, and keep one DM and (in a paper's read) one ArUco.
        const bool is_anchor = (worst == 0 && *anchor_is_tl) || (worst == 2 && !*anchor_is_tl);
        const int dms_left = (has_tl ? 1 : 0) + (has_br ? 1 : 0) - (worst == 0 || worst == 2 ? 1 : 0);
        const int arucos_left =
            (p.aruco_top_right ? 1 : 0) + (p.aruco_bottom_left ? 1 : 0) - (worst == 1 || worst == 3 ? 1 : 0);
        if (worst >= 0 && !is_anchor && dms_left >= 1 && arucos_left >= 1) {
            if (worst == 0) has_tl = false;
            if (worst == 1) p.aruco_top_right.reset();
            if (worst == 2) has_br = false;
            if (worst == 3) p.aruco_bottom_left.reset();
            all = parts();
        }
    }
    setDm(p.dm_top_left, has_tl ? tl_dm : nullptr);
    setDm(p.dm_bottom_right, has_br ? br_dm : nullptr);
    if ((p.dm_top_left && p.dm_top_left->joint) || (p.dm_bottom_right && p.dm_bottom_right->joint))
        p.read_by = ReadBy::JointDataMatrix;
    // Matched with the registry's symbols, none decoded (a decoded one says how it was read).
    if ((p.dm_top_left || p.dm_bottom_right) && (!p.dm_top_left || p.dm_top_left->registry) &&
        (!p.dm_bottom_right || p.dm_bottom_right->registry)) {
        p.read_by = ReadBy::RegistrySymbol;
    }
    p.found = static_cast<std::uint8_t>((has_tl ? kTopLeftDm : 0) | (p.aruco_top_right ? kTopRightAruco : 0) |
                                        (has_br ? kBottomRightDm : 0) | (p.aruco_bottom_left ? kBottomLeftAruco : 0));
    fitLayout(all, p);
    publish();
}

void Combiner::fromIds(std::size_t k, const MarkerRegistry& registry) {
    auto& aruco_used = scratch_.aruco_used;
    if (aruco_used[k] != 0) return;
    const ArucoDetection& a = arucos_[k];
    const Anchor as_tr = anchorOn(tr_cell_, a.corners, tolerance_);
    // Exactly one unbound ArUco where the layout puts the bottom-left marker, and from which the
    // layout puts this one where it is. Under occlusion (ids_drop_one_corner) one of the two
    // suffices: a square with a corner pulled off places its partner two cells away badly, while
    // the other square still places it well; the layout fit below then checks both squares.
    std::size_t partner = 0;
    int partners = 0;
    for (std::size_t j = 0; j < arucos_.size(); ++j) {
        if (j == k || aruco_used[j] != 0) continue;
        const bool forward = as_tr.near(arucos_[j].corners, bl_cell_);
        const bool back = anchorOn(bl_cell_, arucos_[j].corners, tolerance_).near(a.corners, tr_cell_);
        if (!(forward && back) && !(options_.ids_drop_one_corner && (forward || back))) continue;
        partner = j;
        ++partners;
    }
    if (partners != 1) return;
    const ArucoDetection& b = arucos_[partner];
    const auto found = registry.find({a.id, b.id});
    if (found.match != MarkerRegistry::Match::One) return; // unknown, or two stations share the ids
    if (dataMatrixDisagrees(as_tr, *found.payload)) return;

    const Parts parts{Part{false, tl_cell_, {}}, Part{true, tr_cell_, a.corners}, Part{false, br_cell_, {}},
                      Part{true, bl_cell_, b.corners}};
    PatternDetection& p = freshRecord();
    fitLayout(parts, p);
    // The two squares must be one print: their eight corners fit one layout homography, or seven
    // of them do where an occluder pulled one corner off (DetectorOptions::ids_drop_one_corner).
    const double limit = idsLayoutLimitPx(as_tr.cell_px);
    if (p.layout_rms_px > limit && options_.ids_drop_one_corner) fitLayoutWithoutWorstCorner(parts, p);
    if (p.layout_rms_px > limit) return; // (the record stays in the pool)
    p.payload.assign(*found.payload);
    p.read_by = ReadBy::IdsRegistry;
    p.id_top_right = a.id;
    p.id_bottom_left = b.id;
    p.aruco_top_right = a;
    p.aruco_bottom_left = b;
    setDm(p.dm_top_left, nullptr);
    setDm(p.dm_bottom_right, nullptr);
    p.found = kTopRightAruco | kBottomLeftAruco;
    aruco_used[k] = aruco_used[partner] = 1;
    publish();
}

} // namespace

void combinePatterns(const std::vector<DataMatrixDetection>& dms, const std::vector<ArucoDetection>& arucos,
                     const DetectorOptions& options, CombinerScratch& scratch, std::vector<PatternDetection>& patterns,
                     double tolerance) {
    for (auto& p : patterns)
        scratch.pool.push_back(std::move(p));
    patterns.clear();
    Combiner combiner(dms, arucos, options, tolerance, scratch, patterns);
    // The paper's rule first: a Data Matrix that reads with an ArUco never reads alone.
    for (std::size_t i = 0; i < dms.size(); ++i)
        combiner.fromDataMatrix(i, false);
    if (options.read_dm_box_alone) {
        for (std::size_t i = 0; i < dms.size(); ++i)
            combiner.fromDataMatrix(i, true);
    }
    // Only ArUco markers no Data Matrix claimed; only with a registry of the detector's K.
    if (options.registry && options.registry->idCount() == options.id_count) {
        for (std::size_t k = 0; k < arucos.size(); ++k)
            combiner.fromIds(k, *options.registry);
    }
}

} // namespace fima::detect
