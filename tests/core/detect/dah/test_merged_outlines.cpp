// The merged-outline search (DetectorOptions::merged_outline_search, core/detect/dah/guided_search.hpp):
// a dark occluder on the white gaps between cells joins their borders into one contour, so no
// cell is a quad of its own. With the search the pattern reads (the whole outline, or a pair of
// cells); without it, it does not; and it costs nothing in a frame that reads anyway.
// The searches' own stage timers and debug images (the merged outlines, the guided search).
#include <gtest/gtest.h>

#include <algorithm>

#include <opencv2/imgproc.hpp>

#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/dah_marker.hpp"

using namespace fima;

namespace {

using test::dahMarker;

// A dark disc of `radius` grid units at grid point (x, y) (0..17, y down from the pattern's top
// left as printed), drawn into the scene's image.
void disc(sim::Scene& scene, double x, double y, double radius, int grey) {
    const auto& c = scene.quad("pattern")->corners;
    const float w = marker::dah::kGridUnits;
    const std::array<cv::Point2f, 4> grid{cv::Point2f(0, 0), cv::Point2f(w, 0), cv::Point2f(w, w), cv::Point2f(0, w)};
    std::array<cv::Point2f, 4> image;
    for (std::size_t i = 0; i < 4; ++i)
        image[i] = cv::Point2f(static_cast<float>(c[i].x), static_cast<float>(c[i].y));
    const cv::Mat h = cv::getPerspectiveTransform(grid.data(), image.data());
    std::vector<cv::Point2f> ring, out;
    for (int k = 0; k < 48; ++k) {
        const double a = 2 * CV_PI * k / 48;
        ring.emplace_back(static_cast<float>(x + radius * std::cos(a)), static_cast<float>(y + radius * std::sin(a)));
    }
    cv::perspectiveTransform(ring, out, h);
    std::vector<cv::Point> poly;
    poly.reserve(out.size());
    for (const auto& p : out)
        poly.emplace_back(cvRound(p.x), cvRound(p.y));
    cv::fillConvexPoly(scene.image, poly, cv::Scalar(grey), cv::LINE_AA);
}

sim::Scene view(const marker::Marker& m, std::uint32_t i, std::vector<std::string> covered = {}) {
    sim::SceneOptions o;
    o.seed = i;
    o.blur_sigma_px = 0.6;
    o.noise_sigma = 2.0;
    o.covered_quads = std::move(covered);
    return sim::renderScene(m, sim::CameraModel{}, sim::facingPose(230, 10, -15, 36.0 * i + 5), o).value();
}

struct Reads {
    int off = 0;
    int on = 0;
};

} // namespace

TEST(MergedOutlines, APatternWhoseFourCellsAnOccluderJoinedReadsByItsOutline) {
    const marker::Marker m = dahMarker("DOCK Z-64");
    Reads reads;
    for (std::uint32_t i = 0; i < 10; ++i) {
        sim::Scene scene = view(m, i);
        disc(scene, 8.5, 8.5, 1.1, 25); // on the centre of the cross of white gaps
        detect::DetectorOptions o;
        o.merged_outline_search = false;
        const auto off = detect::detect(scene.image, o);
        reads.off += off.patterns.empty() ? 0 : 1;
        EXPECT_EQ(off.outline_decodes, 0);
        o.merged_outline_search = true;
        const auto on = detect::detect(scene.image, o);
        ASSERT_LE(on.patterns.size(), 1U);
        if (on.patterns.empty()) continue;
        ++reads.on;
        EXPECT_EQ(on.patterns[0].payload, "DOCK Z-64");
        EXPECT_TRUE(!off.patterns.empty() || on.outline_decodes > 0);
    }
    EXPECT_LE(reads.off, 2) << "the disc must join the cells, or the test shows nothing";
    EXPECT_GE(reads.on, 8);
}

TEST(MergedOutlines, TwoNeighbouringCellsJoinedReadAsAPair) {
    // The top row hidden; a disc on the gap between the bottom-left ArUco and the bottom-right
    // Data Matrix joins them.
    const marker::Marker m = dahMarker("DOCK I-16");
    Reads reads;
    for (std::uint32_t i = 0; i < 10; ++i) {
        sim::Scene scene = view(m, i, {"aruco_top_right", "box_top_left"});
        disc(scene, 8.5, 12.5, 1.0, 25);
        detect::DetectorOptions o;
        o.merged_outline_search = false;
        reads.off += detect::detect(scene.image, o).patterns.empty() ? 0 : 1;
        o.merged_outline_search = true;
        const auto on = detect::detect(scene.image, o);
        ASSERT_LE(on.patterns.size(), 1U);
        if (on.patterns.empty()) continue;
        ++reads.on;
        EXPECT_EQ(on.patterns[0].payload, "DOCK I-16");
        EXPECT_EQ(on.patterns[0].found, detect::kBottomLeftAruco | detect::kBottomRightDm);
    }
    EXPECT_LE(reads.off, 2);
    EXPECT_GE(reads.on, 8);
}

TEST(MergedOutlines, AFrameThatReadsTriesNoOutline) {
    const marker::Marker m = dahMarker("DOCK Z-64");
    for (std::uint32_t i = 0; i < 5; ++i) {
        const sim::Scene scene = view(m, i);
        const auto r = detect::detect(scene.image, detect::DetectorOptions{});
        ASSERT_EQ(r.patterns.size(), 1U);
        EXPECT_EQ(r.outline_decodes, 0);
    }
}

TEST(MergedOutlines, QuadsWithoutTheGapsOfAPatternAreNotDecoded) {
    // Frames without a print, on the textured backgrounds (a cage's tiles are quads): the gap check
    // turns every outline away before it is decoded, so an empty frame costs what it did.
    const marker::Marker m = dahMarker("DOCK Z-64");
    int tried = 0, frames = 0;
    for (std::uint32_t i = 0; i < 12; ++i) {
        sim::SceneOptions o;
        o.seed = i;
        o.noise_sigma = 2.0;
        o.draw_marker = false;
        o.background = static_cast<sim::Background>(1 + i % 3); // cage, lines, clutter
        const auto scene = sim::renderScene(m, sim::CameraModel{}, sim::facingPose(230, 10, -15, 30.0 * i), o);
        ASSERT_TRUE(scene);
        const auto r = detect::detect(scene->image, detect::DetectorOptions{});
        EXPECT_TRUE(r.patterns.empty());
        tried += r.outline_decodes;
        frames += r.candidates_aruco > 0 ? 1 : 0;
    }
    EXPECT_GT(frames, 3) << "the backgrounds must hold quads, or the test shows nothing";
    EXPECT_EQ(tried, 0);
}

namespace {

// Pixels of a debug image drawn in colour (the frame itself is grey in all three channels).
int colouredPixels(const cv::Mat& bgr) {
    std::vector<cv::Mat> ch;
    cv::split(bgr, ch);
    cv::Mat differs = (ch[0] != ch[1]) | (ch[1] != ch[2]);
    return cv::countNonZero(differs);
}

const cv::Mat* image(const detect::DebugImages& debug, const std::string& name) {
    for (const auto& [n, img] : debug.images) {
        if (n == name) return &img;
    }
    return nullptr;
}

} // namespace

// The merged-outline search has its own timer (inside decode_ms) and debug image, which shows the
// cells it decoded; off, neither.
TEST(MergedOutlines, TheSearchHasItsOwnTimerAndDebugImage) {
    const marker::Marker m = dahMarker("DOCK Z-64");
    int searched = 0;
    for (std::uint32_t i = 0; i < 10 && searched < 3; ++i) {
        sim::Scene scene = view(m, i);
        disc(scene, 8.5, 8.5, 1.1, 25);
        detect::DebugImages debug;
        const auto r = detect::detect(scene.image, detect::DetectorOptions{}, &debug);
        if (r.outline_decodes == 0) continue;
        ++searched;
        EXPECT_GT(r.times.outline_ms, 0);
        EXPECT_GE(r.times.decode_ms, r.times.outline_ms + r.times.guided_ms + r.times.joint_ms);
        const cv::Mat* outlines = image(debug, "7-merged-outlines");
        ASSERT_NE(outlines, nullptr);
        EXPECT_GT(colouredPixels(*outlines), 0) << "the cells it decoded are drawn";
        detect::DetectorOptions off;
        off.merged_outline_search = false;
        detect::DebugImages none;
        const auto r_off = detect::detect(scene.image, off, &none);
        EXPECT_EQ(r_off.times.outline_ms, 0);
        EXPECT_EQ(image(none, "7-merged-outlines"), nullptr);
    }
    EXPECT_GE(searched, 3) << "the disc must make the detector search outlines";
}

// The guided search likewise: a cell the contour filter did not find (covered) is decoded where
// the others predict it, timed and drawn; and every enabled read path has its image.
TEST(GuidedSearch, TheSearchHasItsOwnTimerAndDebugImage) {
    const marker::Marker m = dahMarker("DOCK Z-64");
    const sim::Scene scene = view(m, 3, {"box_top_left"});
    detect::DetectorOptions o;
    o.registry = std::make_shared<const detect::MarkerRegistry>(
        detect::MarkerRegistry::build({"DOCK Z-64"}, marker::kDefaultIdCount).value());
    detect::DebugImages debug;
    const auto r = detect::detect(scene.image, o, &debug);
    ASSERT_EQ(r.patterns.size(), 1U);
    ASSERT_GT(r.guided_decodes, 0) << "the covered cell is tried where the others predict it";
    EXPECT_GT(r.times.guided_ms, 0);
    EXPECT_GE(r.times.decode_ms, r.times.guided_ms);
    std::vector<std::string> names;
    for (const auto& [name, img] : debug.images)
        names.push_back(name);
    for (const char* expected :
         {"2-candidates", "3-detections", "4-dm-joint", "5-dm-registry", "6-guided", "7-merged-outlines"}) {
        EXPECT_NE(std::find(names.begin(), names.end(), expected), names.end()) << expected;
    }
    EXPECT_GT(colouredPixels(*image(debug, "6-guided")), 0);
}
