#include "core/detect/dah/guided_search.hpp"

#include <array>
#include <string_view>

#include <opencv2/imgproc.hpp>

#include "core/detect/aruco/aruco_decoder.hpp"
#include "core/detect/dah/dah_layout.hpp"
#include "core/detect/datamatrix/dm_registry.hpp"
#include "core/detect/workspace.hpp"
#include "core/geometry/quad.hpp"
#include "core/geometry/warp.hpp"
#include "core/marker/marker_ids.hpp"

namespace fima::detect {
namespace {

bool inFrame(const Quad& q, const cv::Mat& img) {
    for (const auto& p : q) {
        if (p.x < 1 || p.y < 1 || p.x > img.cols - 2 || p.y > img.rows - 2) return false;
    }
    return true;
}

// The detection already read at `q` (its centre within 0.3 of a side of q's), if any.
template <typename Found>
const Found* readAt(const std::vector<Found>& found, const Quad& q, const Corners& (*corners)(const Found&)) {
    const double s = geometry::quadMeanSide(q);
    for (const auto& f : found) {
        if (cv::norm(geometry::quadCentre(corners(f)) - geometry::quadCentre(q)) < 0.3 * s) return &f;
    }
    return nullptr;
}
template <typename Found>
bool alreadyRead(const std::vector<Found>& found, const Quad& q, const Corners& (*corners)(const Found&)) {
    return readAt(found, q, corners) != nullptr;
}
const Corners& dmCorners(const DataMatrixDetection& d) { return d.box; }
const Corners& arucoCorners(const ArucoDetection& a) { return a.corners; }

bool mapsTo(std::string_view dm_text, int id, DahCell aruco_cell, int id_count) {
    if (dm_text.size() < 2) return false;
    const auto ids = marker::markerIds(dm_text.substr(1), id_count);
    if (!ids) return false;
    return id == (aruco_cell == DahCell::TopRight ? ids->top_right : ids->bottom_left);
}

// Decodes predicted cells not read yet (their corners refined first), counting the attempts.
struct CellDecoder {
    const ImagePyramid& pyramid;
    const DetectorOptions& options;
    DetectorWorkspace& ws;
    std::vector<DataMatrixDetection>& dms;
    std::vector<ArucoDetection>& arucos;
    std::vector<Quad>& tried_at; // every cell decoded, for the debug images
    int tried = 0;

    [[nodiscard]] Quad refined(const Quad& q) const {
        return refineQuad(pyramid.levels.front(), q, std::clamp(0.06 * geometry::quadMeanSide(q), 2.0, 8.0), ws.refine);
    }
    // The decoded Data Matrix is left in ws.dm.
    bool tryDm(const Quad& q) {
        if (!inFrame(q, pyramid.levels.front()) || alreadyRead(dms, q, dmCorners)) return false;
        ++tried;
        tried_at.push_back(q);
        return readBoxedDataMatrix(pyramid, refined(q), options, ws.decode, ws.dm);
    }
    std::optional<ArucoDetection> tryAruco(const Quad& q) {
        if (!inFrame(q, pyramid.levels.front()) || alreadyRead(arucos, q, arucoCorners)) return std::nullopt;
        ++tried;
        tried_at.push_back(q);
        return decodeAruco(pyramid, refined(q), options);
    }
    // Both decoders on a cell whose kind is not known; whether either read something (appended).
    bool tryEither(const Quad& q) {
        if (tryDm(q)) {
            appendDataMatrix(dms, ws.dm_pool, ws.dm);
            return true;
        }
        if (auto a = tryAruco(q)) {
            arucos.push_back(*a);
            return true;
        }
        return false;
    }
};

// The image quad of the grid points `to` through the homography `h`.
Quad mapQuad(const cv::Matx33d& h, const std::array<cv::Point2f, 4>& to) {
    Quad q;
    for (std::size_t i = 0; i < 4; ++i) {
        const cv::Vec3d v = h * cv::Vec3d(to[i].x, to[i].y, 1);
        q[i] = cv::Point2f(static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2]));
    }
    return q;
}

// The image quad of `cell` when `anchor` (image corners) is `anchor_cell`.
Quad predict(DahCell anchor_cell, const Corners& anchor, DahCell cell) {
    return mapQuad(geometry::perspectiveTransform(dahCellCorners(anchor_cell), anchor), dahCellCorners(cell));
}

// Does the white gap between merged cells show along `gaps` (segments in the grid units of
// `to_image`, each along a gap's centre line)? At each of 12 points per segment the gap's centre
// is compared with the black borders 0.75 units to either side (an ArUco's border, a finder
// box's band): a quarter of the points must be brighter there by the least contrast. A dark tile
// of a background, or any quad without the DAH's gaps, fails at once, before eight decodes.
bool gapsShow(const cv::Mat& gray, const cv::Matx33d& to_image,
              std::initializer_list<std::pair<cv::Point2f, cv::Point2f>> gaps, double min_contrast) {
    const auto at = [&](cv::Point2f p) {
        const cv::Vec3d v = to_image * cv::Vec3d(p.x, p.y, 1);
        const int x = cvRound(v[0] / v[2]), y = cvRound(v[1] / v[2]);
        return x >= 0 && y >= 0 && x < gray.cols && y < gray.rows ? static_cast<int>(gray.at<std::uint8_t>(y, x)) : -1;
    };
    int points = 0, white = 0;
    for (const auto& [from, to] : gaps) {
        const cv::Point2f d = to - from;
        const cv::Point2f side = cv::Point2f(-d.y, d.x) * static_cast<float>(0.75 / std::max(1e-6, cv::norm(d)));
        for (int k = 0; k < 12; ++k) {
            const cv::Point2f p = from + d * static_cast<float>((k + 0.5) / 12);
            const int centre = at(p), left = at(p + side), right = at(p - side);
            ++points;
            if (centre >= 0 && left >= 0 && right >= 0 && centre > std::max(left, right) + min_contrast) ++white;
        }
    }
    return 4 * white >= points;
}

// The corners of a w x h rectangle whose top-left corner is at (x, y), y down.
std::array<cv::Point2f, 4> rect(float x, float y, float w, float h) {
    return {cv::Point2f(x, y), cv::Point2f(x + w, y), cv::Point2f(x + w, y + h), cv::Point2f(x, y + h)};
}

} // namespace

int searchMergedOutlines(const ImagePyramid& pyramid, const Candidates& candidates, const DetectorOptions& options,
                         DetectorWorkspace& ws, std::vector<DataMatrixDetection>& dms,
                         std::vector<ArucoDetection>& arucos) {
    CellDecoder cells{pyramid, options, ws, dms, arucos, ws.outline_tried};
    using marker::dah::kCellUnits;
    using marker::dah::kGapUnits;
    constexpr auto c = static_cast<float>(kCellUnits);
    constexpr auto g = static_cast<float>(kGapUnits);
    constexpr float w = 2 * c + g; // the pattern's side, and a pair of cells' long side
    const double min_cell = options.min_marker_side_px;
    const cv::Mat& gray = pyramid.levels.front();
    constexpr float m = c + g / 2; // a gap's centre line
    const auto outline = [&](const Quad& q) {
        if (alreadyRead(arucos, q, arucoCorners) || alreadyRead(dms, q, dmCorners)) return;
        const double a = cv::norm(q[1] - q[0]) + cv::norm(q[3] - q[2]); // two opposite sides
        const double b = cv::norm(q[2] - q[1]) + cv::norm(q[0] - q[3]); // the other two
        const double ratio = std::max(a, b) / std::max(1e-9, std::min(a, b));
        if (ratio < 1.35) {
            // The whole pattern: its four cells' borders merged into one outline. Its cross of
            // gaps must show, but for the middle (where an occluder joined the cells).
            if (geometry::quadMeanSide(q) * c / w < min_cell) return;
            const cv::Matx33d to_image = geometry::perspectiveTransform(rect(0, 0, w, w), q);
            if (!gapsShow(gray, to_image,
                          {{{m, 0.5F}, {m, c - 1}},
                           {{m, c + g + 1}, {m, w - 0.5F}},
                           {{0.5F, m}, {c - 1, m}},
                           {{c + g + 1, m}, {w - 0.5F, m}}},
                          options.min_contrast)) {
                return;
            }
            for (const float x : {0.0F, c + g})
                for (const float y : {0.0F, c + g})
                    cells.tryEither(mapQuad(to_image, rect(x, y, c, c)));
        } else if (ratio > 1.6 && ratio < 2.8) {
            // Two neighbouring cells merged, the long sides taken as 0-1 and 3-2; the gap between
            // them must show.
            if (std::min(a, b) / 2 < min_cell) return;
            const Quad pair = a > b ? q : Quad{q[1], q[2], q[3], q[0]};
            const cv::Matx33d to_image = geometry::perspectiveTransform(rect(0, 0, w, c), pair);
            if (!gapsShow(gray, to_image, {{{m, 0.5F}, {m, c - 0.5F}}}, options.min_contrast)) return;
            for (const float x : {0.0F, c + g})
                cells.tryEither(mapQuad(to_image, rect(x, 0, c, c)));
        }
    };
    for (const auto& candidate : candidates.arucos)
        outline(candidate.quad);
    for (const auto& candidate : candidates.nested)
        outline(candidate.quad);
    return cells.tried;
}

int searchPredictedCells(const ImagePyramid& pyramid, const DetectorOptions& options, DetectorWorkspace& ws,
                         std::vector<DataMatrixDetection>& dms, std::vector<ArucoDetection>& arucos,
                         std::size_t first_dm, std::size_t first_aruco) {
    CellDecoder decoder{pyramid, options, ws, dms, arucos, ws.guided_tried};
    auto tryDm = [&decoder](const Quad& q) { return decoder.tryDm(q); };
    auto tryAruco = [&decoder](const Quad& q) { return decoder.tryAruco(q); };
    // A Data Matrix's cell from its prefix, if it is a DAH region.
    auto cellOf = [](const DataMatrixDetection& d, DahCell& cell) {
        if (!d.has_box || d.text.empty()) return false;
        if (d.text[0] == marker::dah::kTopLeftPrefix) {
            cell = DahCell::TopLeft;
        } else if (d.text[0] == marker::dah::kBottomRightPrefix) {
            cell = DahCell::BottomRight;
        } else {
            return false;
        }
        return true;
    };

    // From each Data Matrix: its pattern's orientation is known. (`dms` grows while it is
    // walked: the anchor's corners are copied first.)
    for (std::size_t i = first_dm; i < dms.size(); ++i) {
        DahCell cell;
        if (!cellOf(dms[i], cell)) continue;
        const Corners box = dms[i].box;
        const DahCell friend_cell = cell == DahCell::TopLeft ? DahCell::BottomRight : DahCell::TopLeft;
        if (tryDm(predict(cell, box, friend_cell))) appendDataMatrix(dms, ws.dm_pool, ws.dm);
        for (DahCell a : {DahCell::TopRight, DahCell::BottomLeft}) {
            if (auto found = tryAruco(predict(cell, box, a))) arucos.push_back(*found);
        }
    }
    // From each ArUco: either corner cell; a Data Matrix found must map to the ArUco's id there.
    // The diagonal ArUco is decoded too; the combiner binds it only if the payload maps to it.
    // The cells an ArUco in cell `as` predicts: both Data Matrix regions and the other ArUco.
    struct Around {
        std::array<Quad, 2> dm; // top-left, bottom-right
        Quad other;
    };
    auto around = [&](const Corners& corners, DahCell as) {
        const DahCell other = as == DahCell::TopRight ? DahCell::BottomLeft : DahCell::TopRight;
        return Around{{predict(as, corners, DahCell::TopLeft), predict(as, corners, DahCell::BottomRight)},
                      predict(as, corners, other)};
    };
    // Is the ArUco's pattern already read there? A predicted cell holds a Data Matrix whose
    // payload maps to the ArUco's id in `as`, or an ArUco.
    auto readAround = [&](const ArucoDetection& anchor, const Around& cells, DahCell as) {
        for (const Quad& q : cells.dm) {
            const auto* known = readAt(dms, q, dmCorners);
            if (known && mapsTo(known->text, anchor.id, as, options.id_count)) return true;
        }
        return alreadyRead(arucos, cells.other, arucoCorners);
    };
    // Decodes the predicted cells; whether anything was found.
    auto decodeAround = [&](const ArucoDetection& anchor, const Around& cells, DahCell as) {
        bool any = false;
        for (const Quad& q : cells.dm) {
            if (tryDm(q) && mapsTo(ws.dm.text, anchor.id, as, options.id_count)) {
                appendDataMatrix(dms, ws.dm_pool, ws.dm);
                any = true;
            }
        }
        if (auto found = tryAruco(cells.other)) {
            arucos.push_back(*found);
            any = true;
        }
        return any;
    };
    // Whether anything was found from `corners`, or the pattern was read around them. In the
    // second case the corners are right and the ArUco's cell is known (a marker is in one
    // pattern): only that cell's predictions are decoded, and no corner repair is tried.
    auto fromAruco = [&](const ArucoDetection& anchor, const Corners& corners) {
        const std::array<DahCell, 2> cells_of_aruco{DahCell::TopRight, DahCell::BottomLeft};
        const std::array<Around, 2> predicted{around(corners, cells_of_aruco[0]), around(corners, cells_of_aruco[1])};
        for (std::size_t h = 0; h < 2; ++h) {
            if (readAround(anchor, predicted[h], cells_of_aruco[h])) {
                decodeAround(anchor, predicted[h], cells_of_aruco[h]);
                return true;
            }
        }
        bool any = false;
        for (std::size_t h = 0; h < 2; ++h)
            any = decodeAround(anchor, predicted[h], cells_of_aruco[h]) || any;
        return any;
    };
    const std::size_t n_arucos = arucos.size();
    for (std::size_t k = first_aruco; k < n_arucos; ++k) {
        const ArucoDetection anchor = arucos[k];
        if (fromAruco(anchor, anchor.corners) || !options.guided_corner_repair) continue;
        // Nothing where this ArUco predicts its pattern's cells: an occluder may have pulled one
        // of its corners (its bits still decode), which throws every prediction off. Each corner
        // in turn is put where the other three make it a parallelogram, and the cells predicted
        // again; what is found there is bound as above (a Data Matrix only where its payload
        // maps to this ArUco's id), so a wrong guess costs decode attempts, never a wrong read.
        for (std::size_t c = 0; c < 4; ++c) {
            Corners repaired = anchor.corners;
            repaired[c] = anchor.corners[(c + 1) % 4] + anchor.corners[(c + 3) % 4] - anchor.corners[(c + 2) % 4];
            if (fromAruco(anchor, repaired)) break;
        }
    }
    // Data Matrix regions found from an ArUco predict their friend and the other ArUco in turn.
    for (std::size_t i = first_dm; i < dms.size(); ++i) {
        const DataMatrixDetection& d = dms[i];
        if (!d.has_box || d.text.empty()) continue;
        const DahCell cell = d.text[0] == marker::dah::kTopLeftPrefix ? DahCell::TopLeft : DahCell::BottomRight;
        const Corners box = d.box;
        for (DahCell a : {DahCell::TopRight, DahCell::BottomLeft}) {
            if (auto found = tryAruco(predict(cell, box, a))) arucos.push_back(*found);
        }
    }
    return decoder.tried;
}

} // namespace fima::detect
