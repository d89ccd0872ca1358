// The tracked read (core/pose/pattern_tracks.hpp) and its false-read analysis: a track continues
// through frames that show part of its pattern where predicted, and never through a print that is
// elsewhere, another print, or a frame without it. Each "no read" has a twin that reads, so a
// test fails when the path reads too much or too little.
#include <gtest/gtest.h>

#include <cmath>

#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/pose/pattern_points.hpp"
#include "core/pose/pattern_tracks.hpp"
#include "core/pose/pose_stage.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/dah_marker.hpp"

using namespace fima;
using detect::ReadBy;

namespace {

constexpr int kK = marker::kDefaultIdCount;
const std::vector<std::string> kBothBoxes{"box_top_left", "box_bottom_right"};

using test::dahMarker;

pose::CameraIntrinsics intrinsics() {
    pose::CameraIntrinsics c;
    c.matrix = sim::CameraModel{}.matrix();
    return c;
}

// An approach: the pattern 300 mm away at frame 0, 2 mm closer and 0.5 mm to the side per frame.
sim::Pose approach(int frame) { return sim::facingPose(300 - 2.0 * frame, 8, 4, 2, {0.5 * frame - 10, 3}); }

cv::Mat frameOf(const marker::Marker& m, const sim::Pose& p, std::uint32_t seed,
                std::vector<std::string> covered = {}) {
    sim::SceneOptions o;
    o.seed = seed;
    o.noise_sigma = 2;
    o.blur_sigma_px = 0.5;
    o.covered_quads = std::move(covered);
    return sim::renderScene(m, sim::CameraModel{}, p, o).value().image;
}

// The pipeline's ordered stage (core/pose/pose_stage.hpp): detector reads, then continued tracks,
// poses seeded by the tracker, tracks updated. One ArUco gives 4 corners, fewer than the reader's
// rule asks by default (pose.min_corners 8), and at 300 mm (47 px) their pose's rotation is
// uncertain by degrees: these tests take the rule's limits off (`loose`) to see the tracking
// itself; ByDefaultOneArucoGivesNoValidPose checks what the reader's own rule makes of it.
struct Sequence {
    detect::Detector detector;
    pose::PoseStage stage;
    static pose::PoseStageOptions options(pose::TrackOptions o, bool loose) {
        pose::PoseStageOptions so;
        so.tracks = o;
        if (loose) so.tracker.pose.validity = pose::anySolvedPose();
        return so;
    }
    explicit Sequence(pose::TrackOptions o = {}, bool loose = true) : stage(options(o, loose)) {}

    std::vector<std::pair<detect::PatternDetection, pose::PoseEstimate>> step(std::int64_t frame, const cv::Mat& img) {
        detect::DetectionResult d;
        detector.detect(img, d);
        const auto poses = stage.poseFrame(frame, d, intrinsics(), 50);
        std::vector<std::pair<detect::PatternDetection, pose::PoseEstimate>> out;
        refused.clear();
        for (std::size_t i = 0; i < d.patterns.size(); ++i) {
            if (poses[i].pose.valid()) {
                out.emplace_back(d.patterns[i], poses[i].pose);
            } else {
                refused += std::string(pose::statusName(poses[i].pose.status)) + " ";
            }
        }
        return out;
    }
    std::string refused; // the statuses of the step's patterns without a valid pose
};

// A payload other than `payload` whose top-right ArUco id is the same (1 in K payloads).
std::string sameTopRightId(const std::string& payload) {
    const int want = marker::markerIds(payload, kK).value().top_right;
    for (int i = 0;; ++i) {
        std::string p = "SWAP-" + std::to_string(i);
        if (p != payload && marker::markerIds(p, kK).value().top_right == want) return p;
    }
}

} // namespace

TEST(PatternTracks, PredictionExtrapolatesAtConstantVelocity) {
    pose::PatternTrack t;
    t.previous = pose::RigidTransform{};
    t.previous->translation = {0, 0, 300};
    t.previous_frame = 10;
    t.pose.translation = {2, 0, 296};
    t.pose.rotation = pose::rotationFromEuler({0, 0, 1});
    t.pose_frame = 12;
    const auto p = pose::predictPose(t, 16, 15);
    EXPECT_NEAR(p.translation[0], 6, 1e-9);
    EXPECT_NEAR(p.translation[2], 288, 1e-9);
    EXPECT_NEAR(pose::eulerFromRotation(p.rotation).yaw, 3, 1e-6);
    // No velocity from a previous pose too old: the last pose.
    EXPECT_NEAR(pose::predictPose(t, 16, 1).translation[2], 296, 1e-9);
}

TEST(PatternTracks, ContinuesThroughFramesThatShowOneArucoWherePredicted) {
    const auto m = dahMarker("ST-042/DOCK");
    Sequence seq;
    for (int f = 0; f < 4; ++f) { // lock: read by the detector itself
        const auto r = seq.step(f, frameOf(m, approach(f), 10 + f));
        ASSERT_EQ(r.size(), 1U) << f;
        EXPECT_EQ(r[0].first.read_by, ReadBy::DataMatrix);
    }
    // Both Data Matrix regions and the bottom-left ArUco covered: the detector alone reads nothing.
    for (int f = 4; f < 24; ++f) {
        const sim::Pose truth = approach(f);
        const cv::Mat img = frameOf(m, truth, 10 + f, {"box_top_left", "box_bottom_right", "aruco_bottom_left"});
        ASSERT_TRUE(detect::detect(img).patterns.empty()) << f;
        const auto r = seq.step(f, img);
        ASSERT_EQ(r.size(), 1U) << f << ": " << seq.refused;
        EXPECT_EQ(r[0].first.read_by, ReadBy::Tracked);
        EXPECT_EQ(r[0].first.payload, "ST-042/DOCK");
        EXPECT_EQ(r[0].first.found, detect::kTopRightAruco);
        EXPECT_NEAR(r[0].second.camera_from_target.translation[2], truth.translation[2], 0.02 * truth.translation[2]);
        EXPECT_NEAR(r[0].second.camera_from_target.translation[0], truth.translation[0], 2.0);
    }
}

// Under the reader's own rule, the same frames (one ArUco of the pattern in view) give no valid
// pose, so no tracked read; the frames before, with the whole pattern, do.
TEST(PatternTracks, ByDefaultOneArucoGivesNoValidPose) {
    const auto m = dahMarker("ST-042/DOCK");
    Sequence seq({}, false);
    for (int f = 0; f < 4; ++f)
        ASSERT_EQ(seq.step(f, frameOf(m, approach(f), 10 + f)).size(), 1U) << f;
    for (int f = 4; f < 8; ++f) {
        const cv::Mat img = frameOf(m, approach(f), 10 + f, {"box_top_left", "box_bottom_right", "aruco_bottom_left"});
        EXPECT_TRUE(seq.step(f, img).empty()) << f;
    }
}

TEST(PatternTracks, EndsAfterMaxFramesWithoutARealRead) {
    const auto m = dahMarker("ST-042/DOCK");
    pose::TrackOptions o;
    o.max_frames = 10;
    Sequence seq(o);
    ASSERT_EQ(seq.step(0, frameOf(m, approach(0), 1)).size(), 1U);
    int continued = 0;
    for (int f = 1; f < 20; ++f)
        continued += static_cast<int>(seq.step(f, frameOf(m, approach(f), 1 + f, kBothBoxes)).size());
    EXPECT_EQ(continued, 10); // frames 1..10, then the track may no longer live on tracked reads
}

TEST(PatternTracks, APrintElsewhereOrAFrameWithoutThePrintIsNoRead) {
    const auto m = dahMarker("ST-042/DOCK");
    Sequence seq;
    ASSERT_EQ(seq.step(0, frameOf(m, approach(0), 1)).size(), 1U);
    ASSERT_EQ(seq.step(1, frameOf(m, approach(1), 2)).size(), 1U);
    // The same print, Data Matrix covered, 0.45 of a cell from where the track predicts it (beyond
    // the 0.35 allowed), then 60 mm away: no read.
    const double cell_mm = 50.0 * marker::dah::kCellUnits / marker::dah::kGridUnits;
    for (const double shift : {0.45 * cell_mm, 60.0}) {
        sim::Pose moved = approach(2);
        moved.translation[0] += shift;
        EXPECT_TRUE(seq.step(2, frameOf(m, moved, 3, kBothBoxes)).empty()) << shift;
    }
    // A frame without the print: no read.
    sim::SceneOptions none;
    none.draw_marker = false;
    none.seed = 4;
    EXPECT_TRUE(seq.step(3, sim::renderScene(m, sim::CameraModel{}, approach(3), none).value().image).empty());
    // The twin: where predicted, give or take 0.2 of a cell, it reads again.
    sim::Pose near = approach(4);
    near.translation[0] += 0.2 * cell_mm;
    const auto r = seq.step(4, frameOf(m, near, 5, kBothBoxes));
    ASSERT_EQ(r.size(), 1U);
    EXPECT_EQ(r[0].first.read_by, ReadBy::Tracked);
}

TEST(PatternTracks, ASwappedPrintEndsTheTrackOnceItsOwnDataMatrixReads) {
    const auto a = dahMarker("ST-042/DOCK");
    // Another print, its ids unlike the track's: never continued.
    const auto other = dahMarker("ST-043/DOCK");
    {
        Sequence seq;
        ASSERT_EQ(seq.step(0, frameOf(a, approach(0), 1)).size(), 1U);
        ASSERT_EQ(seq.step(1, frameOf(a, approach(1), 2)).size(), 1U);
        EXPECT_TRUE(seq.step(2, frameOf(other, approach(2), 3, kBothBoxes)).empty());
    }
    // A print whose top-right id is the track's (the documented risk, 1 in K): continued while
    // its Data Matrix is hidden, and the track ends at the first frame that reads it.
    const std::string swapped_payload = sameTopRightId("ST-042/DOCK");
    const auto swapped = dahMarker(swapped_payload);
    Sequence seq;
    ASSERT_EQ(seq.step(0, frameOf(a, approach(0), 1)).size(), 1U);
    ASSERT_EQ(seq.step(1, frameOf(a, approach(1), 2)).size(), 1U);
    const auto risk =
        seq.step(2, frameOf(swapped, approach(2), 3, {"box_top_left", "box_bottom_right", "aruco_bottom_left"}));
    ASSERT_EQ(risk.size(), 1U);
    EXPECT_EQ(risk[0].first.payload, "ST-042/DOCK");
    const auto read = seq.step(3, frameOf(swapped, approach(3), 4));
    ASSERT_EQ(read.size(), 1U);
    EXPECT_EQ(read[0].first.payload, swapped_payload);
    EXPECT_NE(read[0].first.read_by, ReadBy::Tracked);
    for (int f = 4; f < 8; ++f) { // the new print's track goes on; the old one never again
        const auto r = seq.step(f, frameOf(swapped, approach(f), 1 + f, kBothBoxes));
        ASSERT_EQ(r.size(), 1U) << f;
        EXPECT_EQ(r[0].first.payload, swapped_payload) << f;
        EXPECT_EQ(r[0].first.read_by, ReadBy::Tracked) << f;
    }
}

TEST(PatternTracks, OffOrWithoutALockNothingIsContinued) {
    const auto m = dahMarker("ST-042/DOCK");
    pose::TrackOptions off;
    off.enabled = false;
    Sequence seq(off);
    ASSERT_EQ(seq.step(0, frameOf(m, approach(0), 1)).size(), 1U);
    EXPECT_TRUE(seq.step(1, frameOf(m, approach(1), 2, kBothBoxes)).empty());
    Sequence fresh; // no track yet: a partial first frame is no read
    EXPECT_TRUE(fresh.step(0, frameOf(m, approach(0), 1, kBothBoxes)).empty());
    // Going back in frame numbers starts a new sequence: the old tracks are gone.
    Sequence back;
    ASSERT_EQ(back.step(10, frameOf(m, approach(10), 1)).size(), 1U);
    EXPECT_TRUE(back.step(5, frameOf(m, approach(5), 2, kBothBoxes)).empty());
}
