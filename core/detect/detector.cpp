#include "core/detect/detector.hpp"

#include <chrono>

#include <opencv2/imgproc.hpp>

#include "core/detect/aruco/aruco_decoder.hpp"
#include "core/detect/candidates.hpp"
#include "core/detect/contours.hpp"
#include "core/detect/dah/guided_search.hpp"
#include "core/detect/dah/pattern_combiner.hpp"
#include "core/detect/datamatrix/dm_bare.hpp"
#include "core/detect/datamatrix/dm_clock_grid.hpp"
#include "core/detect/datamatrix/dm_registry.hpp"
#include "core/detect/datamatrix/dm_sampling.hpp"
#include "core/detect/datamatrix/dm_soft.hpp"
#include "core/detect/workspace.hpp"
#include "core/geometry/quad.hpp"

namespace fima::detect {
namespace {

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

// Edge search half-width at full resolution for a quad found on `level`.
double searchPx(const Quad& q, int level) {
    return std::clamp(0.04 * geometry::quadMeanSide(q), 2.0, 6.0) + 0.75 * (1 << level);
}

bool sameAruco(const ArucoDetection& a, const ArucoDetection& b) {
    const cv::Point2f ca = (a.corners[0] + a.corners[2]) * 0.5F, cb = (b.corners[0] + b.corners[2]) * 0.5F;
    return a.id == b.id && cv::norm(ca - cb) < 0.2 * cv::norm(a.corners[0] - a.corners[1]);
}

// Whether `outer` holds the centre of `inner` and `inner` covers at most half its area. Markers
// do not nest: a candidate that holds a marker read already is not one (the whole pattern's
// outline, two cells merged on a coarse level, a card around a pattern).
bool holds(const Quad& outer, const Quad& inner) {
    return std::abs(geometry::quadArea(inner)) <= 0.5 * std::abs(geometry::quadArea(outer)) &&
           geometry::insideConvexQuad(outer, geometry::quadCentre(inner));
}

bool holdsReadMarker(const Quad& q, const DetectionResult& result) {
    return std::any_of(result.arucos.begin(), result.arucos.end(),
                       [&](const auto& a) { return holds(q, a.corners); }) ||
           std::any_of(result.data_matrices.begin(), result.data_matrices.end(),
                       [&](const auto& d) { return holds(q, d.box); });
}

void drawQuad(cv::Mat& img, const std::array<cv::Point2f, 4>& q, const cv::Scalar& colour) {
    for (std::size_t i = 0; i < 4; ++i)
        cv::line(img, q[i], q[(i + 1) % 4], colour, 1, cv::LINE_AA);
    cv::circle(img, q[0], 3, colour, -1, cv::LINE_AA);
}

} // namespace

void appendDataMatrix(std::vector<DataMatrixDetection>& list, std::vector<DataMatrixDetection>& pool,
                      const DataMatrixDetection& dm) {
    if (pool.empty()) {
        list.push_back(dm);
        return;
    }
    list.push_back(std::move(pool.back()));
    pool.pop_back();
    list.back() = dm; // copy-assigned: the strings keep their capacity
}

Detector::Detector(DetectorOptions options)
    : options_(std::move(options)), ws_(std::make_unique<DetectorWorkspace>()) {}
Detector::~Detector() = default;
Detector::Detector(Detector&&) noexcept = default;
Detector& Detector::operator=(Detector&&) noexcept = default;

DetectionResult detect(const cv::Mat& gray, const DetectorOptions& options, DebugImages* debug) {
    DetectionResult result;
    Detector(options).detect(gray, result, debug);
    return result;
}

void Detector::detect(const cv::Mat& gray, DetectionResult& result, DebugImages* debug) {
    DetectorWorkspace& ws = *ws_;
    const DetectorOptions& options = options_;
    // Last frame's records go back to the pools (their strings keep their capacity).
    for (auto& d : result.data_matrices)
        ws.dm_pool.push_back(std::move(d));
    result.data_matrices.clear();
    for (auto& p : result.patterns)
        ws.combiner.pool.push_back(std::move(p));
    result.patterns.clear();
    result.arucos.clear();
    result.times = {};
    result.candidates_aruco = result.candidates_dm = result.zxing_grid_reads = result.guided_decodes = 0;
    result.outline_decodes = result.soft_reads = 0;
    ws.decode.registry_ms = 0;
    ws.decode.soft_reads_left = kSoftReadsPerFrame;
    ws.decode.soft_reads = 0;
    ws.guided_tried.clear();
    ws.outline_tried.clear();
    const std::uint64_t misses_before = ws.decode.cache.misses();
    if (gray.empty() || gray.type() != CV_8UC1 || !options.dictionary) return;
    const auto t_start = Clock::now();

    // 1. Preprocess: pyramid, adaptive threshold on the candidate levels.
    auto t = Clock::now();
    auto& levels = ws.levels;
    candidateLevels(options, gray.size(), levels);
    ImagePyramid& pyramid = ws.pyramid;
    buildPyramid(gray, levels.back() + 2, pyramid);
    while (!levels.empty() && levels.back() >= static_cast<int>(pyramid.levels.size()))
        levels.pop_back();
    ws.binaries.resize(levels.size());
    for (std::size_t i = 0; i < levels.size(); ++i)
        binarize(pyramid.levels[static_cast<std::size_t>(levels[i])], options, ws.binaries[i], ws.threshold);
    result.times.preprocess_ms = msSince(t);

    // 2. Contours with hierarchy, and the filter.
    t = Clock::now();
    ws.trees.resize(levels.size());
    for (std::size_t i = 0; i < levels.size(); ++i)
        findContourTree(ws.binaries[i], ws.trees[i]);
    Candidates& candidates = ws.candidates;
    filterContours(ws.trees, levels, gray.size(), options, ws.filter, candidates);
    result.candidates_aruco = static_cast<int>(candidates.arucos.size());
    result.candidates_dm = static_cast<int>(candidates.dm_regions.size());
    result.times.contours_ms = msSince(t);

    // 3-4. Warp to canonical views and decode.
    t = Clock::now();
    const bool want_dm = options.mode == DetectMode::Dah || options.mode == DetectMode::DataMatrixBox;
    const bool want_aruco = options.mode == DetectMode::Dah || options.mode == DetectMode::Aruco;
    auto addAruco = [&](std::optional<ArucoDetection> a) {
        if (!a) return;
        for (const auto& existing : result.arucos) {
            if (sameAruco(existing, *a)) return;
        }
        result.arucos.push_back(*a);
    };
    // A Data Matrix may be reached twice (as a DM region, and as a quad that is not an ArUco).
    auto addDm = [&](const DataMatrixDetection& d) {
        const cv::Point2f c = (d.box[0] + d.box[2]) * 0.5F;
        for (const auto& e : result.data_matrices) {
            if (e.text == d.text && cv::norm((e.box[0] + e.box[2]) * 0.5F - c) < 0.3 * cv::norm(e.box[0] - e.box[1])) {
                return;
            }
        }
        appendDataMatrix(result.data_matrices, ws.dm_pool, d);
    };
    ws.failed_count = 0;
    const bool joint = options.mode == DetectMode::Dah && options.read_dm_jointly;
    auto addBoxedDm = [&](const Quad& box) {
        if (readBoxedDataMatrix(pyramid, box, options, ws.decode, ws.dm)) {
            addDm(ws.dm);
            return true;
        }
        if (joint && ws.decode.symbol_count > 0) { // kept for the joint read
            if (ws.failed_boxes.size() <= ws.failed_count) ws.failed_boxes.emplace_back();
            FailedBox& f = ws.failed_boxes[ws.failed_count++];
            f.box = box;
            f.symbol_count = std::min<std::size_t>(ws.decode.symbol_count, f.symbols.size());
            for (std::size_t i = 0; i < f.symbol_count; ++i) {
                const SampledSymbol& s = ws.decode.symbols[i];
                f.symbols[i].size = s.size;
                f.symbols[i].rotation = s.rotation;
                f.symbols[i].finder_score = s.finder_score;
                f.symbols[i].contrast = s.contrast;
                f.symbols[i].black_plane = s.black_plane;
                f.symbols[i].white_plane = s.white_plane;
                f.symbols[i].modules.assign(s.modules.begin(), s.modules.end());
            }
        }
        return false;
    };
    auto addOptionalDm = [&](const std::optional<DataMatrixDetection>& d) {
        if (d) addDm(*d);
    };
    // Each candidate's corners are refined on the full-resolution image just before it is decoded
    // (not in dm mode: a bare symbol's clock-track sides are not edges to fit lines to), unless
    // it holds a marker read already. A DM region that holds a smaller one's centre (a dark card
    // around a pattern) comes after the others, so that what it holds is read first.
    const bool refine = options.refine_corners && options.mode != DetectMode::DataMatrix;
    auto refined = [&](Quad& q, int level, bool& done) {
        if (!refine || done) return;
        const auto t_refine = Clock::now();
        q = refineQuad(gray, q, searchPx(q, level), ws.refine);
        done = true;
        result.times.refine_ms += msSince(t_refine);
    };
    auto& dm_order = ws.dm_order;
    dm_order.clear();
    for (const bool holding : {false, true}) {
        for (std::size_t i = 0; i < candidates.dm_regions.size(); ++i) {
            const Quad& box = candidates.dm_regions[i].box;
            const bool holds_one = std::any_of(candidates.dm_regions.begin(), candidates.dm_regions.end(),
                                               [&](const DmRegion& r) { return holds(box, r.box); });
            if (holds_one == holding) dm_order.push_back(i);
        }
    }
    for (const std::size_t i : dm_order) {
        auto& region = candidates.dm_regions[i];
        if (holdsReadMarker(region.box, result)) continue; // neither refined nor decoded
        refined(region.box, region.level, region.refined);
        if (want_dm && addBoxedDm(region.box)) continue;
        // A large ArUco can look like a box to the threshold (a hollowed border): try it as one.
        if (want_aruco) addAruco(decodeAruco(pyramid, region.box, options));
    }
    for (auto& c : candidates.arucos) {
        if (holdsReadMarker(c.quad, result)) continue;
        refined(c.quad, c.level, c.refined);
        if (want_aruco) {
            auto a = decodeAruco(pyramid, c.quad, options);
            if (a) {
                addAruco(a);
                continue;
            }
        }
        // A finder box whose hole an occluder broke is not recognised as one by its contours.
        if (want_dm) addBoxedDm(c.quad);
    }
    if (options.mode == DetectMode::DataMatrix) {
        // Bare symbols: every quad of ink is a candidate outline (DM regions included); where
        // ZXing's detector reads nothing in it, the symbol's own finder patterns may.
        auto readBare = [&](const Quad& q) {
            auto d = decodeBareDataMatrix(pyramid, q);
            if (!d && options.read_bare_by_finder) d = readBareByFinder(gray, q);
            addOptionalDm(d);
        };
        for (const auto& c : candidates.arucos)
            readBare(c.quad);
        for (const auto& r : candidates.dm_regions)
            readBare(r.box);
        // Blobs of ink the quad filter did not keep (a bare symbol's ragged outline).
        if (options.read_bare_by_finder) {
            bareSymbolOutlines(ws.trees, levels, options.min_marker_side_px, ws.bare_outlines);
            for (const auto& q : ws.bare_outlines) {
                const cv::Point2f c = geometry::quadCentre(q);
                const bool read =
                    std::any_of(result.data_matrices.begin(), result.data_matrices.end(), [&](const auto& d) {
                        return cv::norm(geometry::quadCentre(d.box) - c) < 0.3 * geometry::quadMeanSide(d.box);
                    });
                if (!read) addOptionalDm(readBareByFinder(gray, q));
            }
        }
        if (result.data_matrices.empty()) addOptionalDm(decodeWholeFrameDataMatrix(gray));
    }
    ws.joint.clear();
    if (joint && ws.failed_count >= 2) {
        const auto t_joint = Clock::now();
        readFailedBoxPairs(ws.failed_boxes, ws.failed_count, ws.decode, ws.joint);
        for (const auto& d : ws.joint)
            addDm(d);
        result.times.joint_ms = msSince(t_joint);
    }
    if (options.mode == DetectMode::Dah && options.guided_search) {
        const auto t_guided = Clock::now();
        result.guided_decodes = searchPredictedCells(pyramid, options, ws, result.data_matrices, result.arucos);
        result.times.guided_ms = msSince(t_guided);
    }
    result.times.decode_ms = msSince(t) - result.times.refine_ms; // the refinement timed apart

    // 5. Combine into patterns.
    t = Clock::now();
    if (options.mode == DetectMode::Dah) {
        combinePatterns(result.data_matrices, result.arucos, options, ws.combiner, result.patterns);
    }
    result.times.combine_ms = msSince(t);
    // Nothing read: occluders may have merged cells' outlines (decode the cells of those, then again).
    if (options.mode == DetectMode::Dah && options.merged_outline_search && result.patterns.empty()) {
        t = Clock::now();
        const std::size_t dms_before = result.data_matrices.size(), arucos_before = result.arucos.size();
        // The outlines of merged cells are what holdsReadMarker skipped.
        const double refine_before = result.times.refine_ms;
        for (auto& c : candidates.arucos)
            refined(c.quad, c.level, c.refined);
        result.outline_decodes =
            searchMergedOutlines(pyramid, candidates, options, ws, result.data_matrices, result.arucos);
        if (result.data_matrices.size() > dms_before || result.arucos.size() > arucos_before) {
            if (options.guided_search) { // from the new detections only
                result.guided_decodes += searchPredictedCells(pyramid, options, ws, result.data_matrices, result.arucos,
                                                              dms_before, arucos_before);
            }
            combinePatterns(result.data_matrices, result.arucos, options, ws.combiner, result.patterns);
        }
        result.times.outline_ms = msSince(t) - (result.times.refine_ms - refine_before);
        result.times.decode_ms += result.times.outline_ms;
    }
    result.times.registry_ms = ws.decode.registry_ms;
    result.soft_reads = ws.decode.soft_reads;
    result.zxing_grid_reads = static_cast<int>(ws.decode.cache.misses() - misses_before);
    result.times.total_ms = msSince(t_start);

    if (debug) {
        for (std::size_t i = 0; i < ws.binaries.size(); ++i) {
            debug->images.emplace_back("1-threshold-level" + std::to_string(levels[i]), ws.binaries[i].clone());
        }
        cv::Mat cand;
        cv::cvtColor(gray, cand, cv::COLOR_GRAY2BGR);
        for (const auto& c : candidates.arucos)
            drawQuad(cand, c.quad, {0, 200, 255});
        for (const auto& r : candidates.dm_regions)
            drawQuad(cand, r.box, {255, 120, 0});
        debug->images.emplace_back("2-candidates", cand);
        cv::Mat found;
        cv::cvtColor(gray, found, cv::COLOR_GRAY2BGR);
        for (const auto& a : result.arucos) {
            drawQuad(found, a.corners, {0, 220, 0});
            cv::putText(found, std::to_string(a.id), a.corners[0], cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 220, 0}, 1);
        }
        for (const auto& d : result.data_matrices) {
            drawQuad(found, d.box, {255, 0, 255});
            cv::putText(found, d.text, d.box[3], cv::FONT_HERSHEY_SIMPLEX, 0.5, {255, 0, 255}, 1);
        }
        for (const auto& p : result.patterns) {
            drawQuad(found, p.outer, {0, 0, 255});
            cv::putText(found, std::string(readByName(p.read_by)), p.outer[0] + cv::Point2f(0, -6),
                        cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 0, 255}, 1);
        }
        debug->images.emplace_back("3-detections", found);
        // One image per read path beyond the paper's rule, where it ran (docs/detector.md).
        const auto readPathImage = [&](const std::string& name, const auto& draw) {
            cv::Mat img;
            cv::cvtColor(gray, img, cv::COLOR_GRAY2BGR);
            draw(img);
            debug->images.emplace_back(name, img);
        };
        const cv::Scalar tried_colour{0, 200, 255}, read_colour{0, 220, 0}, symbol_colour{255, 0, 255};
        const auto drawDms = [&](cv::Mat& img, bool DataMatrixDetection::*flag) {
            for (const auto& d : result.data_matrices) {
                if (!(d.*flag)) continue;
                drawQuad(img, d.box, symbol_colour);
                cv::putText(img, d.text, d.box[3], cv::FONT_HERSHEY_SIMPLEX, 0.5, symbol_colour, 1);
            }
        };
        if (joint) {
            // The finder boxes no symbol was read in alone (orange), what the joint read made of them.
            readPathImage("4-dm-joint", [&](cv::Mat& img) {
                for (std::size_t i = 0; i < ws.failed_count; ++i)
                    drawQuad(img, ws.failed_boxes[i].box, tried_colour);
                drawDms(img, &DataMatrixDetection::joint);
            });
        }
        if (options.mode == DetectMode::Dah && options.read_dm_by_registry && options.registry) {
            readPathImage("5-dm-registry", [&](cv::Mat& img) { drawDms(img, &DataMatrixDetection::registry); });
        }
        const auto drawTried = [&](cv::Mat& img, const std::vector<Quad>& tried) {
            for (const auto& q : tried)
                drawQuad(img, q, tried_colour);
            for (const auto& a : result.arucos) {
                for (const auto& q : tried) {
                    if (cv::norm(geometry::quadCentre(a.corners) - geometry::quadCentre(q)) <
                        0.3 * geometry::quadMeanSide(q)) {
                        drawQuad(img, a.corners, read_colour);
                        break;
                    }
                }
            }
            for (const auto& d : result.data_matrices) {
                for (const auto& q : tried) {
                    if (d.has_box && cv::norm(geometry::quadCentre(d.box) - geometry::quadCentre(q)) <
                                         0.3 * geometry::quadMeanSide(q)) {
                        drawQuad(img, d.box, symbol_colour);
                        break;
                    }
                }
            }
        };
        if (options.mode == DetectMode::Dah && options.guided_search) {
            // The predicted cells decoded (orange), the sub-markers read there.
            readPathImage("6-guided", [&](cv::Mat& img) { drawTried(img, ws.guided_tried); });
        }
        if (options.mode == DetectMode::Dah && options.merged_outline_search) {
            readPathImage("7-merged-outlines", [&](cv::Mat& img) { drawTried(img, ws.outline_tried); });
        }
    }
    pyramid.levels.front().release(); // the caller's frame is not kept
}

} // namespace fima::detect
