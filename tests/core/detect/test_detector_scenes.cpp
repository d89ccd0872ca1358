// The detector on synthetic infrared scenes made in the test from the generator and the scene
// renderer: perspective up to 60°, pattern sides ~100-400 px, blur, noise, low contrast, uneven
// light, clutter, and 10 random occluding circles. Payloads must be right, never wrong, and
// corners within 0.5 px of the truth.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <random>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/dah_marker.hpp"
#include "tests/support/random_views.hpp"

using namespace fima;

namespace {

using test::dahMarker;

// How hard the random views are.
using Difficulty = test::ViewRange;
constexpr Difficulty kModerate{};
constexpr Difficulty kHarsh{100, 400, 60, 1.4};

struct Tally {
    int frames = 0, read = 0, wrong = 0, corners = 0, corners_bad = 0;
    double worst_corner = 0;
};

// Detects in `frames` random scenes; checks every read against the truth.
Tally run(const std::string& payload, int frames, int occluders, std::uint32_t seed, const Difficulty& d) {
    const marker::Marker m = dahMarker(payload);
    const sim::CameraModel cam;
    std::mt19937 rng(seed);
    Tally t;
    while (t.frames < frames) {
        const test::RandomView c = test::randomView(rng, cam, occluders, d);
        auto scene = sim::renderScene(m, cam, c.pose, c.options);
        if (!scene) continue; // out of view: draw another
        ++t.frames;
        const auto result = detect::detect(scene->image);
        if (result.patterns.empty()) {
            // FIMA_DUMP_DIR=dir writes the frames that were not read, to open and debug.
            if (const char* dir = std::getenv("FIMA_DUMP_DIR")) { // NOLINT(concurrency-mt-unsafe): one thread
                cv::imwrite(std::string(dir) + "/miss-" + std::to_string(seed) + "-" + std::to_string(t.frames) +
                                ".png",
                            scene->image);
                std::printf("miss %d: side %.0f px, blur %.2f, noise %.1f, ink %.2f, exposure %.0f\n", t.frames,
                            c.side_px, c.options.blur_sigma_px, c.options.noise_sigma, c.options.ink_reflectance,
                            c.options.exposure);
            }
        }
        for (const auto& p : result.patterns) {
            if (p.payload != payload) {
                ++t.wrong;
                continue;
            }
            ++t.read;
            // Corners of the found sub-markers, and the sub-markers' sub-pixel accuracy.
            auto check = [&](const detect::Corners& found, const char* truth_name) {
                const sim::ImageQuad* q = scene->quad(truth_name);
                for (std::size_t k = 0; k < 4; ++k) {
                    const double e = cv::norm(cv::Point2d(found[k]) - q->corners[k]);
                    t.worst_corner = std::max(t.worst_corner, e);
                    ++t.corners;
                    t.corners_bad += e > 0.5 ? 1 : 0;
                }
            };
            if (p.dm_top_left) check(p.dm_top_left->box, "box_top_left");
            if (p.dm_bottom_right) check(p.dm_bottom_right->box, "box_bottom_right");
            if (p.aruco_top_right) check(p.aruco_top_right->corners, "aruco_top_right");
            if (p.aruco_bottom_left) check(p.aruco_bottom_left->corners, "aruco_bottom_left");
        }
    }
    return t;
}

} // namespace

void report(const char* name, const Tally& t) {
    std::printf("%s: %d/%d read (%.1f%%), %d wrong, %d/%d corners over 0.5 px (worst %.2f px)\n", name, t.read,
                t.frames, 100.0 * t.read / t.frames, t.wrong, t.corners_bad, t.corners, t.worst_corner);
}

TEST(DetectorScenes, CleanFramesAreReadWithSubPixelCorners) {
    const Tally t = run("DAH-pattern", 120, 0, 7, kModerate);
    report("clean", t);
    EXPECT_EQ(t.wrong, 0);
    EXPECT_GE(t.read * 100, t.frames * 98) << "the paper's floor is 97% on clean images";
    // Occluder-free corners are sub-pixel: allow a few blurred, grazing-angle outliers.
    EXPECT_LE(t.corners_bad, t.corners / 100);
}

// Up to 60° of tilt, 1.4 px of blur, 100 px patterns: DM modules down to ~2 px along the
// foreshortened axis. Measured when this test was written: 92% (110/120); 93% (112/120) before
// the soft Data Matrix re-read (dm_soft.hpp), 98% (118/120) with it when first measured, 97.5%
// (117/120) at f9ca085 and since. The floor guards against regressions.
TEST(DetectorScenes, HarshFramesAreMostlyRead) {
    const Tally t = run("DAH-pattern", 120, 0, 7, kHarsh);
    report("clean, harsh views", t);
    EXPECT_EQ(t.wrong, 0);
    EXPECT_GE(t.read * 100, t.frames * 95);
}

TEST(DetectorScenes, OccludedFramesBeatThePapersFloor) {
    const Tally t = run("ST-042/DOCK", 120, 10, 11, kModerate);
    report("occluded", t);
    EXPECT_EQ(t.wrong, 0);
    EXPECT_GE(t.read * 1000, t.frames * 673) << "the paper's floor is 67.3% under occlusion";
    // 80% (96/120) before the soft Data Matrix re-read, 100% with it (without a registry) when first
    // measured, 98.3% (118/120) at f9ca085 and since.
    EXPECT_GE(t.read * 100, t.frames * 95);
    // Corners an occluder touches stay on the print (refineQuad drops the edge points the
    // occluder displaced and refits each side): 5 of 1236 were over 0.5 px when this was
    // written, 24 without the refit.
    EXPECT_LE(t.corners_bad, t.corners / 100);
}

TEST(DetectorScenes, OtherPatternsInViewAreNotConfused) {
    // Two patterns in one frame: each read with its own payload.
    const marker::Marker a = dahMarker("ST-001"), b = dahMarker("ST-002");
    const sim::CameraModel cam;
    auto sa = sim::renderScene(a, cam, sim::facingPose(250, 10, 0, 0, {-60, 0})).value();
    auto sb = sim::renderScene(b, cam, sim::facingPose(250, -10, 0, 30, {60, 0})).value();
    cv::Mat both;
    cv::min(sa.image, sb.image, both); // the two prints side by side (ink is dark)
    const auto result = detect::detect(both);
    std::vector<std::string> payloads;
    for (const auto& p : result.patterns)
        payloads.push_back(p.payload);
    std::sort(payloads.begin(), payloads.end());
    EXPECT_EQ(payloads, (std::vector<std::string>{"ST-001", "ST-002"}));
}

// A dark card around the print (its frame a finder box's proportions: a DM region to the
// contour filter) holds both Data Matrix regions. It is read after them, and then not at all:
// it holds markers read already, so no soft re-read of the frame's budget goes to it. Each of
// the card's frames tried: of the pattern's size (the card's band as thin as a finder box's,
// read as a region) and larger (its band three times as thick).
TEST(DetectorScenes, ACardAroundThePatternSpendsNoReadOnIt) {
    const marker::Marker m = dahMarker("DAH-pattern");
    const sim::CameraModel cam;
    for (const double scale : {1.6, 2.2}) {
        auto scene = sim::renderScene(m, cam, sim::facingPose(300, 0, 0, 0)).value();
        const sim::ImageQuad* tl = scene.quad("box_top_left");
        const sim::ImageQuad* br = scene.quad("box_bottom_right");
        ASSERT_TRUE(tl && br);
        const cv::Point2d centre = (tl->corners[0] + br->corners[2]) * 0.5;
        const double half = scale * cv::norm(tl->corners[0] - br->corners[2]) / std::sqrt(2.0) / 2;
        const double band = half * (1 - std::sqrt(0.77)); // the hole covers 0.77 of the card
        const auto corner = [&](double d) { return cv::Point(cvRound(centre.x + d), cvRound(centre.y + d)); };
        cv::rectangle(scene.image, corner(-half), corner(half), cv::Scalar(25), -1);
        cv::rectangle(scene.image, corner(-half + band), corner(half - band), cv::Scalar(235), -1);
        const auto clean = sim::renderScene(m, cam, sim::facingPose(300, 0, 0, 0)).value();
        // The print back on the card's white middle.
        const double print = half - band - 4;
        const cv::Rect middle(corner(-print), corner(print));
        clean.image(middle).copyTo(scene.image(middle));

        const auto result = detect::detect(scene.image);
        ASSERT_EQ(result.patterns.size(), 1U) << scale;
        EXPECT_EQ(result.patterns[0].payload, "DAH-pattern");
        EXPECT_GE(result.candidates_dm, 3) << scale << ": the card is a DM region";
        EXPECT_EQ(result.soft_reads, 0) << scale;
    }
}

// aruco mode: single tag36h10 markers from 30 to 400 px, tilted up to 60°, blurred and noisy.
TEST(DetectorScenes, SingleArucoMarkersFromThirtyPixels) {
    marker::MarkerRequest r;
    r.kind = marker::MarkerKind::Aruco;
    r.size_mm = 50;
    const sim::CameraModel cam;
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(0, 1);
    detect::DetectorOptions options;
    options.mode = detect::DetectMode::Aruco;
    options.min_marker_side_px = 24;
    int frames = 0, read = 0, wrong = 0, small_frames = 0, small_read = 0;
    double worst = 0;
    while (frames < 80) {
        r.aruco_id = static_cast<int>(rng() % 2320);
        const marker::Marker m = marker::buildMarker(r).value();
        // Half of the frames with markers of 30-60 px, the far end of an ArUco's range.
        const double side = frames % 2 == 0 ? 30 + 30 * u(rng) : 60 + 340 * u(rng);
        sim::SceneOptions o;
        o.seed = static_cast<std::uint32_t>(rng());
        o.blur_sigma_px = 0.3 + 0.7 * u(rng);
        o.noise_sigma = 1.5 + 3 * u(rng);
        o.falloff = 0.5 * u(rng);
        o.background = static_cast<sim::Background>(rng() % 4);
        const double tilt = (side < 60 ? 40 : 60) * u(rng);
        auto scene = sim::renderScene(m, cam, sim::facingPose(cam.fx * 50 / side, tilt, 0, 360 * u(rng)), o);
        if (!scene) continue;
        ++frames;
        small_frames += side < 60 ? 1 : 0;
        const auto result = detect::detect(scene->image, options);
        for (const auto& a : result.arucos) {
            if (a.id != *r.aruco_id) {
                ++wrong;
                continue;
            }
            ++read;
            small_read += side < 60 ? 1 : 0;
            const sim::ImageQuad* q = scene->quad("aruco");
            for (std::size_t k = 0; k < 4; ++k)
                worst = std::max(worst, cv::norm(cv::Point2d(a.corners[k]) - q->corners[k]));
        }
    }
    std::printf("aruco: %d/%d read (%d/%d under 60 px), %d wrong, worst corner %.2f px\n", read, frames, small_read,
                small_frames, wrong, worst);
    EXPECT_EQ(wrong, 0);
    EXPECT_GE(read, frames * 97 / 100);
    EXPECT_LE(worst, 0.5);
}

// The 4-bit correction of tag36h10 against textures with no marker: no id in any frame.
TEST(DetectorScenes, NoFalseIdsOnMarkerlessTextures) {
    marker::MarkerRequest r;
    r.payload = "unused";
    const marker::Marker m = marker::buildMarker(r).value();
    const sim::CameraModel cam;
    int false_ids = 0, frames = 0, candidates = 0;
    for (std::uint32_t seed = 0; seed < 80; ++seed) {
        sim::SceneOptions o;
        o.seed = seed;
        o.draw_marker = false;
        o.background = static_cast<sim::Background>(seed % 4);
        o.noise_sigma = 2 + seed % 4;
        o.blur_sigma_px = 0.5;
        auto scene = sim::renderScene(m, cam, sim::facingPose(300), o).value();
        for (auto mode : {detect::DetectMode::Dah, detect::DetectMode::Aruco}) {
            detect::DetectorOptions options;
            options.mode = mode;
            const auto result = detect::detect(scene.image, options);
            false_ids += static_cast<int>(result.arucos.size() + result.patterns.size() + result.data_matrices.size());
            candidates += result.candidates_aruco + result.candidates_dm;
        }
        ++frames;
    }
    std::printf("markerless: %d frames, %d candidates decoded, %d false reads\n", frames, candidates, false_ids);
    EXPECT_EQ(false_ids, 0);
    EXPECT_GT(candidates, 100) << "the textures must offer the decoder candidates to reject";
}

// dmbox mode: the Table 1 "Data Matrix with box" marker on its own, and the bare Data Matrix.
TEST(DetectorScenes, BoxedAndBareDataMatrixMarkers) {
    const sim::CameraModel cam;
    std::mt19937 rng(9);
    std::uniform_real_distribution<double> u(0, 1);
    for (const auto kind : {marker::MarkerKind::DataMatrixBox, marker::MarkerKind::DataMatrix}) {
        marker::MarkerRequest r;
        r.kind = kind;
        r.payload = "ST-042/DOCK";
        const marker::Marker m = marker::buildMarker(r).value();
        detect::DetectorOptions options;
        options.mode = kind == marker::MarkerKind::DataMatrixBox ? detect::DetectMode::DataMatrixBox
                                                                 : detect::DetectMode::DataMatrix;
        int frames = 0, read = 0, wrong = 0;
        while (frames < 30) {
            sim::SceneOptions o;
            o.seed = static_cast<std::uint32_t>(rng());
            o.blur_sigma_px = 0.3 + 0.6 * u(rng);
            o.noise_sigma = 1.5 + 3 * u(rng);
            o.background = static_cast<sim::Background>(rng() % 4);
            const double side = 150 + 250 * u(rng);
            auto scene = sim::renderScene(m, cam, sim::facingPose(cam.fx * 50 / side, 40 * u(rng), 0, 360 * u(rng)), o);
            if (!scene) continue;
            ++frames;
            const auto result = detect::detect(scene->image, options);
            for (const auto& d : result.data_matrices) {
                if (d.text == r.payload) {
                    ++read;
                } else {
                    ++wrong;
                }
            }
        }
        std::printf("%s: %d/%d read, %d wrong\n", std::string(marker::kindName(kind)).c_str(), read, frames, wrong);
        EXPECT_EQ(wrong, 0);
        EXPECT_GE(read, frames * 9 / 10) << marker::kindName(kind);
    }
}
