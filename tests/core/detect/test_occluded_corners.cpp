// Corners an occluder pulled off a sub-marker's square: the edge refinement that follows a corner
// far off back to the print over several passes, and the guided search that repairs a pulled corner of the only ArUco
// marker decoded. Each test has the option or step it checks switched off, or the error put back, and must then fail.
#include <gtest/gtest.h>

#include <algorithm>
#include <string_view>

#include "core/detect/candidates.hpp"
#include "core/detect/dah/guided_search.hpp"
#include "core/detect/detector.hpp"
#include "core/detect/workspace.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/sim/scene.hpp"

using namespace fima;

namespace {

struct View {
    sim::Scene scene;
    detect::Quad quad(const std::string& name) const {
        const sim::ImageQuad* q = scene.quad(name);
        detect::Quad out{};
        for (std::size_t i = 0; i < 4; ++i)
            out[i] = cv::Point2f(static_cast<float>(q->corners[i].x), static_cast<float>(q->corners[i].y));
        return out;
    }
};

// A DAH print `distance_mm` from the camera, turned and tilted: sub-markers of about 115 px at
// 105 mm, 77 px at 160 mm.
View dahView(const std::string& payload, double distance_mm) {
    marker::MarkerRequest r;
    r.payload = payload;
    const auto m = marker::buildMarker(r).value();
    sim::SceneOptions o;
    o.seed = 5;
    o.blur_sigma_px = 0.6;
    o.noise_sigma = 2.5;
    o.falloff = 0.2;
    return {sim::renderScene(m, sim::CameraModel{}, sim::facingPose(distance_mm, 20, -10, 25), o).value()};
}

double worstCornerError(const detect::Quad& a, const detect::Quad& b) {
    double worst = 0;
    for (std::size_t i = 0; i < 4; ++i)
        worst = std::max(worst, cv::norm(a[i] - b[i]));
    return worst;
}

double side(const detect::Quad& q) { return cv::norm(q[1] - q[0]); }

} // namespace

TEST(OccludedCorners, ACornerFarOffIsFollowedBackToThePrintOverSeveralPasses) {
    const View v = dahView("ST-042", 105);
    const detect::Quad truth = v.quad("aruco_top_right");
    const double s = side(truth);
    ASSERT_GT(s, 100); // the offset below is then beyond one pass
    // One corner 15% of a side off (the contour's hull cut it): more than one pass can move it,
    // since the search band of both its sides (8 px, the detector's widest) misses the edge
    // near it (one pass leaves it 8.7 px off).
    detect::Quad start = truth;
    start[2] += cv::Point2f(0, static_cast<float>(0.15 * s));
    detect::RefineScratch scratch;
    const detect::Quad refined = detect::refineQuad(v.scene.image, start, 8, scratch);
    EXPECT_LT(worstCornerError(refined, truth), 0.5);
    // Where it starts on the print, it stays there.
    EXPECT_LT(worstCornerError(detect::refineQuad(v.scene.image, truth, 8, scratch), truth), 0.5);
}

TEST(OccludedCorners, APulledCornerOfTheOnlyArucoIsRepairedByTheGuidedSearch) {
    const std::string payload = "ST-042";
    const View v = dahView(payload, 160);
    const auto ids = marker::markerIds(payload, marker::kDefaultIdCount).value();
    detect::DetectorWorkspace ws;
    detect::buildPyramid(v.scene.image, 3, ws.pyramid);
    // The top-right marker decoded with its bottom-right corner pulled a quarter of a side down
    // and out, where nothing else was found.
    detect::ArucoDetection pulled;
    pulled.id = ids.top_right;
    pulled.corners = v.quad("aruco_top_right");
    const double s = side(pulled.corners);
    pulled.corners[2] += cv::Point2f(static_cast<float>(0.12 * s), static_cast<float>(0.22 * s));

    auto search = [&](bool repair) {
        detect::DetectorOptions o;
        o.guided_corner_repair = repair;
        std::vector<detect::DataMatrixDetection> dms;
        std::vector<detect::ArucoDetection> arucos{pulled};
        detect::searchPredictedCells(ws.pyramid, o, ws, dms, arucos);
        return std::pair{dms, arucos};
    };
    const auto [dms, arucos] = search(true);
    ASSERT_FALSE(dms.empty());
    for (const auto& dm : dms) {
        const std::string_view text(dm.text);
        ASSERT_GE(text.size(), 2U);
        EXPECT_EQ(text.substr(1), payload);
    }
    // The bottom-left marker is found from the repaired square too.
    EXPECT_TRUE(std::any_of(arucos.begin(), arucos.end(),
                            [&](const detect::ArucoDetection& a) { return a.id == ids.bottom_left; }));
    // Without the repair, the bent prediction finds nothing.
    const auto [dms_off, arucos_off] = search(false);
    EXPECT_TRUE(dms_off.empty());
    EXPECT_EQ(arucos_off.size(), 1U);
}

TEST(OccludedCorners, ACompletePatternCostsTheGuidedSearchNoDecode) {
    // Every sub-marker read before the search: its predictions all land on what was read, so it
    // decodes nothing, neither the ArUcos' other orientation nor corner repairs (which it did for
    // every ArUco of a complete pattern, 4x the frame's time, before the pattern read around an
    // ArUco counted as explaining it).
    const std::string payload = "ST-042";
    const View v = dahView(payload, 160);
    detect::Detector detector{detect::DetectorOptions{}};
    detect::DetectionResult result;
    detector.detect(v.scene.image, result);
    ASSERT_EQ(result.patterns.size(), 1U);
    ASSERT_EQ(result.patterns[0].found, 0xFU) << "the view must show the whole pattern";
    EXPECT_EQ(result.guided_decodes, 0);
    // A pattern missing its bottom-left ArUco: the search does decode where it is predicted.
    const auto ids = marker::markerIds(payload, marker::kDefaultIdCount).value();
    detect::DetectorWorkspace ws;
    detect::buildPyramid(v.scene.image, 3, ws.pyramid);
    std::vector<detect::DataMatrixDetection> dms = result.data_matrices;
    std::vector<detect::ArucoDetection> arucos;
    for (const auto& a : result.arucos)
        if (a.id != ids.bottom_left) arucos.push_back(a);
    EXPECT_GT(detect::searchPredictedCells(ws.pyramid, detect::DetectorOptions{}, ws, dms, arucos), 0);
    EXPECT_TRUE(std::any_of(arucos.begin(), arucos.end(),
                            [&](const detect::ArucoDetection& a) { return a.id == ids.bottom_left; }));
}
