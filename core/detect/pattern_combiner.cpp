#include "core/detect/pattern_combiner.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <string_view>

#include "core/detect/dah_layout.hpp"
#include "core/detect/decoders.hpp"
#include "core/detect/quad_geometry.hpp"
#include "core/detect/workspace.hpp"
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

template <typename Optional, typename Value>
void assignOptional(Optional& o, const Value& v) {
    if (o) {
        *o = v; // reuses the strings' capacity
    } else {
        o.emplace(v);
    }
}

} // namespace

cv::Matx33d fitHomography(const cv::Point2f* world, const cv::Point2f* image, int n) {
    if (n == 4) {
        return perspectiveTransform({world[0], world[1], world[2], world[3]}, {image[0], image[1], image[2], image[3]});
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
    using Vec8 = cv::Matx<double, 8, 1>;
    using Mat8 = cv::Matx<double, 8, 8>;
    Mat8 ata = Mat8::zeros();
    Vec8 atb = Vec8::zeros();
    for (int i = 0; i < n; ++i) {
        const double x = w[static_cast<std::size_t>(i)][0], y = w[static_cast<std::size_t>(i)][1];
        const double u = m[static_cast<std::size_t>(i)][0], v = m[static_cast<std::size_t>(i)][1];
        const Vec8 ru(x, y, 1, 0, 0, 0, -x * u, -y * u), rv(0, 0, 0, x, y, 1, -x * v, -y * v);
        ata += ru * ru.t() + rv * rv.t();
        atb += ru * u + rv * v;
    }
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
            const Vec8 ju(x / d, y / d, 1 / d, 0, 0, 0, -u * x / d, -u * y / d);
            const Vec8 jv(0, 0, 0, x / d, y / d, 1 / d, -v * x / d, -v * y / d);
            const double eu = u - m[static_cast<std::size_t>(i)][0], ev = v - m[static_cast<std::size_t>(i)][1];
            jtj += ju * ju.t() + jv * jv.t();
            jtr += ju * eu + jv * ev;
        }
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

void combinePatterns(const std::vector<DataMatrixDetection>& dms, const std::vector<ArucoDetection>& arucos,
                     int id_count, CombinerScratch& scratch, std::vector<PatternDetection>& patterns,
                     double tolerance) {
    for (auto& p : patterns)
        scratch.pool.push_back(std::move(p));
    patterns.clear();
    auto& dm_used = scratch.dm_used;
    auto& aruco_used = scratch.aruco_used;
    dm_used.resize(dms.size()); // (resize grows geometrically; assign would allocate exactly)
    aruco_used.resize(arucos.size());
    std::fill(dm_used.begin(), dm_used.end(), 0);
    std::fill(aruco_used.begin(), aruco_used.end(), 0);
    const auto tl_cell = dahCellCorners(DahCell::TopLeft), tr_cell = dahCellCorners(DahCell::TopRight),
               br_cell = dahCellCorners(DahCell::BottomRight), bl_cell = dahCellCorners(DahCell::BottomLeft);
    for (std::size_t i = 0; i < dms.size(); ++i) {
        const auto& anchor = dms[i];
        if (dm_used[i] != 0 || !anchor.has_box || anchor.text.size() < 2) continue;
        const char prefix = anchor.text[0];
        if (prefix != marker::dah::kTopLeftPrefix && prefix != marker::dah::kBottomRightPrefix) continue;
        const std::string_view payload = std::string_view(anchor.text).substr(1);
        const auto ids = marker::markerIds(payload, id_count);
        if (!ids) continue;
        const bool anchor_is_tl = prefix == marker::dah::kTopLeftPrefix;
        const auto& anchor_cell = anchor_is_tl ? tl_cell : br_cell;

        const cv::Matx33d h = perspectiveTransform(anchor_cell, anchor.box);
        const double cell_px = quadMeanSide(anchor.box);
        auto near = [&](const Corners& found, const std::array<cv::Point2f, 4>& cell) {
            const cv::Point2f want = project(h, (cell[0] + cell[2]) * 0.5F);
            return cv::norm(quadCentre(found) - want) < tolerance * cell_px;
        };

        // A record of an earlier frame where there is one (its strings keep their capacity).
        if (scratch.pool.empty()) scratch.pool.emplace_back();
        PatternDetection& p = scratch.pool.back();
        p.payload.assign(payload);
        p.id_top_right = ids->top_right;
        p.id_bottom_left = ids->bottom_left;
        p.found = 0;
        p.aruco_top_right.reset();
        p.aruco_bottom_left.reset();
        p.layout_rms_px = 0;
        bool has_tl = anchor_is_tl, has_br = !anchor_is_tl;
        const DataMatrixDetection* friend_dm = nullptr;
        p.found |= anchor_is_tl ? kTopLeftDm : kBottomRightDm;
        std::array<std::size_t, 2> bound_arucos{};
        std::size_t n_bound = 0;
        for (std::size_t k = 0; k < arucos.size() && n_bound < 2; ++k) {
            if (aruco_used[k] != 0) continue;
            const auto& a = arucos[k];
            if (!p.aruco_top_right && a.id == ids->top_right && near(a.corners, tr_cell)) {
                p.aruco_top_right = a;
                p.found |= kTopRightAruco;
                bound_arucos[n_bound++] = k;
            } else if (!p.aruco_bottom_left && a.id == ids->bottom_left && near(a.corners, bl_cell)) {
                p.aruco_bottom_left = a;
                p.found |= kBottomLeftAruco;
                bound_arucos[n_bound++] = k;
            }
        }
        if (n_bound == 0) continue; // the paper's rule: one DM and one ArUco at least
        const char friend_prefix = anchor_is_tl ? marker::dah::kBottomRightPrefix : marker::dah::kTopLeftPrefix;
        for (std::size_t j = 0; j < dms.size(); ++j) {
            const std::string& t = dms[j].text;
            if (j == i || dm_used[j] != 0 || !dms[j].has_box || t.size() != payload.size() + 1 ||
                t[0] != friend_prefix || std::string_view(t).substr(1) != payload) {
                continue;
            }
            if (!near(dms[j].box, anchor_is_tl ? br_cell : tl_cell)) continue;
            friend_dm = &dms[j];
            (anchor_is_tl ? has_br : has_tl) = true;
            p.found |= anchor_is_tl ? kBottomRightDm : kTopLeftDm;
            dm_used[j] = 1;
            break;
        }
        dm_used[i] = 1;
        for (std::size_t k = 0; k < n_bound; ++k)
            aruco_used[bound_arucos[k]] = 1;
        const DataMatrixDetection* tl_dm = anchor_is_tl ? &anchor : friend_dm;
        const DataMatrixDetection* br_dm = anchor_is_tl ? friend_dm : &anchor;

        // A sub-marker whose corners disagree with the others' (an occluder pulled an edge) is
        // dropped when three or more are found; the outer corners come from the rest.
        struct Part {
            bool present;
            std::array<cv::Point2f, 4> cell;
            Corners corners;
        };
        auto parts = [&] {
            return std::array<Part, 4>{Part{has_tl, tl_cell, has_tl ? tl_dm->box : Corners{}},
                                       Part{p.aruco_top_right.has_value(), tr_cell,
                                            p.aruco_top_right ? p.aruco_top_right->corners : Corners{}},
                                       Part{has_br, br_cell, has_br ? br_dm->box : Corners{}},
                                       Part{p.aruco_bottom_left.has_value(), bl_cell,
                                            p.aruco_bottom_left ? p.aruco_bottom_left->corners : Corners{}}};
        };
        struct Points {
            std::array<cv::Point2f, 16> world, image;
            int n = 0;
        };
        auto pointsWithout = [&](const std::array<Part, 4>& all, int skip) {
            Points pts;
            for (int k = 0; k < 4; ++k) {
                if (k == skip || !all[static_cast<std::size_t>(k)].present) continue;
                for (std::size_t c = 0; c < 4; ++c) {
                    pts.world[static_cast<std::size_t>(pts.n)] = all[static_cast<std::size_t>(k)].cell[c];
                    pts.image[static_cast<std::size_t>(pts.n)] = all[static_cast<std::size_t>(k)].corners[c];
                    ++pts.n;
                }
            }
            return pts;
        };
        auto rmsOf = [&](const cv::Matx33d& fit_h, const Part& part) {
            double sq = 0;
            for (std::size_t c = 0; c < 4; ++c) {
                const cv::Point2f d = project(fit_h, part.cell[c]) - part.corners[c];
                sq += d.dot(d);
            }
            return std::sqrt(sq / 4);
        };
        auto all = parts();
        const int present =
            static_cast<int>(std::count_if(all.begin(), all.end(), [](const Part& x) { return x.present; }));
        if (present >= 3) {
            int worst = -1;
            double worst_rms = std::max(1.5, 0.03 * cell_px);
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
            // Never drop the anchor, and keep one DM and one ArUco.
            const bool is_anchor = (worst == 0 && anchor_is_tl) || (worst == 2 && !anchor_is_tl);
            const int dms_left = (has_tl ? 1 : 0) + (has_br ? 1 : 0) - (worst == 0 || worst == 2 ? 1 : 0);
            const int arucos_left =
                (p.aruco_top_right ? 1 : 0) + (p.aruco_bottom_left ? 1 : 0) - (worst == 1 || worst == 3 ? 1 : 0);
            if (worst >= 0 && !is_anchor && dms_left >= 1 && arucos_left >= 1) {
                if (worst == 0) has_tl = false;
                if (worst == 1) p.aruco_top_right.reset();
                if (worst == 2) has_br = false;
                if (worst == 3) p.aruco_bottom_left.reset();
                p.found &= static_cast<std::uint8_t>(~(1U << static_cast<unsigned>(worst)));
                all = parts();
            }
        }
        if (has_tl) {
            assignOptional(p.dm_top_left, *tl_dm);
        } else {
            p.dm_top_left.reset();
        }
        if (has_br) {
            assignOptional(p.dm_bottom_right, *br_dm);
        } else {
            p.dm_bottom_right.reset();
        }
        const Points pts = pointsWithout(all, -1);
        const cv::Matx33d fit = fitHomography(pts.world.data(), pts.image.data(), pts.n);
        double sq = 0;
        for (int c = 0; c < pts.n; ++c) {
            const cv::Point2f d =
                project(fit, pts.world[static_cast<std::size_t>(c)]) - pts.image[static_cast<std::size_t>(c)];
            sq += d.dot(d);
        }
        p.layout_rms_px = std::sqrt(sq / static_cast<double>(pts.n));
        const auto outer = dahOuterCorners();
        for (std::size_t c = 0; c < 4; ++c)
            p.outer[c] = project(fit, outer[c]);
        patterns.push_back(std::move(p));
        scratch.pool.pop_back();
    }
}

} // namespace fima::detect
