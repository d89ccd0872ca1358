// The validity rule (core/pose/pose.hpp ValidityRule), the docking output's uncertainty
// (core/pose/docking.hpp) and the pose stage's history checks (core/pose/pose_stage.hpp): a pose
// reported valid must be right, whether fresh, seeded or tracked. Each refusal has a twin that
// passes, so a test fails when the rule refuses too much or too little.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/detect/image_quality.hpp"
#include "core/marker/marker.hpp"
#include "core/pose/docking.hpp"
#include "core/pose/pattern_points.hpp"
#include "core/pose/pose.hpp"
#include "core/pose/pose_stage.hpp"
#include "core/sim/scene.hpp"

using namespace fima;
using pose::Correspondences;
using pose::PoseStatus;
using pose::RigidTransform;

namespace {

detect::DataMatrixDetection boxAt(const detect::Corners& c) {
    detect::DataMatrixDetection d;
    d.box = c;
    d.has_box = true;
    return d;
}

detect::ArucoDetection arucoAt(int id, const detect::Corners& c) {
    detect::ArucoDetection a;
    a.id = id;
    a.corners = c;
    return a;
}

pose::CameraIntrinsics camera600() {
    pose::CameraIntrinsics c;
    c.matrix = sim::CameraModel{}.matrix();
    return c;
}

// The corners of the given cells of a 50 mm DAH pattern (docs/dah-pattern.md §3), as
// patternCorrespondences lays them out, projected with Gaussian noise.
Correspondences cells(const std::vector<detect::DahCell>& which, const RigidTransform& truth, double noise_px,
                      std::mt19937& rng, double size_mm = 50) {
    detect::PatternDetection p;
    const auto cam = camera600();
    for (const auto cell : which) {
        const detect::Corners c = pose::projectCell(cell, truth, cam, size_mm);
        if (cell == detect::DahCell::TopLeft) p.dm_top_left = boxAt(c);
        if (cell == detect::DahCell::TopRight) p.aruco_top_right = arucoAt(-1, c);
        if (cell == detect::DahCell::BottomRight) p.dm_bottom_right = boxAt(c);
        if (cell == detect::DahCell::BottomLeft) p.aruco_bottom_left = arucoAt(-1, c);
    }
    Correspondences out = pose::patternCorrespondences(p, size_mm);
    std::normal_distribution<double> n(0, noise_px);
    for (auto& q : out.image)
        q += cv::Point2d(n(rng), n(rng));
    return out;
}

const std::vector<detect::DahCell> kAll{detect::DahCell::TopLeft, detect::DahCell::TopRight,
                                        detect::DahCell::BottomRight, detect::DahCell::BottomLeft};
const std::vector<detect::DahCell> kArucos{detect::DahCell::TopRight, detect::DahCell::BottomLeft};

RigidTransform view(double distance, double yaw = 10, double pitch = 5) {
    const sim::Pose p = sim::facingPose(distance, yaw, pitch, 3, {5, -3});
    return {p.rotation, p.translation};
}

} // namespace

TEST(PoseValidity, TheRuleNamesTheFirstLimitThatFails) {
    pose::PoseEstimate e;
    e.status = PoseStatus::Valid;
    e.rms_px = 0.2;
    e.points = 16;
    e.spread = 0.9;
    e.translation_sd = {0.1, 0.1, 0.3};
    e.rotation_sd_deg = {0.2, 0.2, 0.05};
    const pose::ValidityRule rule;
    EXPECT_EQ(pose::validityStatus(e, rule), PoseStatus::Valid);
    auto with = [&](auto change) {
        pose::PoseEstimate x = e;
        change(x);
        return pose::validityStatus(x, rule);
    };
    EXPECT_EQ(with([](auto& x) { x.rms_px = 3.5; }), PoseStatus::HighError);
    EXPECT_EQ(with([](auto& x) { x.rms_px = std::nan(""); }), PoseStatus::HighError);
    EXPECT_EQ(with([](auto& x) { x.points = 4; }), PoseStatus::FewCorners);
    EXPECT_EQ(with([](auto& x) { x.spread = 0.45; }), PoseStatus::FewCorners);
    EXPECT_EQ(with([](auto& x) {
                  x.ambiguous = true;
                  x.alternative_angle_deg = 20;
              }),
              PoseStatus::Ambiguous);
    EXPECT_EQ(with([](auto& x) {
                  x.ambiguous = true;
                  x.alternative_angle_deg = 2; // both branches alike: the rotation is known anyway
              }),
              PoseStatus::Valid);
    EXPECT_EQ(with([](auto& x) { x.translation_sd[2] = 0.8; }), PoseStatus::Uncertain);
    EXPECT_EQ(with([](auto& x) { x.rotation_sd_deg[1] = 0.8; }), PoseStatus::Uncertain);
    EXPECT_EQ(with([](auto& x) { x.rotation_sd_deg[0] = std::nan(""); }), PoseStatus::Uncertain);
    EXPECT_EQ(with([](auto& x) { x.rotation_sd_deg[1] = 0.74; }), PoseStatus::Valid);
    // Order: the corners' fit first, then their number, the ambiguity, the deviations.
    EXPECT_EQ(with([](auto& x) {
                  x.rms_px = 4;
                  x.points = 4;
              }),
              PoseStatus::HighError);
    EXPECT_EQ(pose::statusName(PoseStatus::Uncertain), "uncertain");
    EXPECT_EQ(pose::statusCode(PoseStatus::TrackDisagrees), 9);
}

TEST(PoseValidity, SpreadIsTheShareOfThePatternTheCornersSpan) {
    std::mt19937 rng(1);
    const auto cam = camera600();
    const auto all = pose::estimatePose(cells(kAll, view(150), 0.05, rng), cam);
    const auto two = pose::estimatePose(cells(kArucos, view(150), 0.05, rng), cam);
    const auto one = pose::estimatePose(cells({detect::DahCell::TopRight}, view(150), 0.05, rng), cam);
    EXPECT_GT(all.spread, 0.9);
    EXPECT_NEAR(two.spread, 0.8, 0.06);
    EXPECT_NEAR(one.spread, 0.45, 0.05);
    EXPECT_TRUE(all.valid()) << pose::statusName(all.status);
    EXPECT_TRUE(two.valid()) << pose::statusName(two.status);
    EXPECT_EQ(one.status, PoseStatus::FewCorners); // 4 corners: too few residuals to believe
}

// The deviations grow with the corners' noise: the same view is valid with clean corners and
// uncertain with noisy ones, seeded by the truth itself or not.
TEST(PoseValidity, NoisyCornersAreUncertainEvenSeededByTheTruth) {
    std::mt19937 rng(2);
    const auto cam = camera600();
    const RigidTransform truth = view(240, 20, 8);
    int clean_valid = 0, noisy_valid = 0, seeded_valid = 0;
    double worst_valid_deg = 0;
    for (int i = 0; i < 100; ++i) {
        const auto clean = pose::estimatePose(cells(kArucos, truth, 0.1, rng), cam);
        clean_valid += clean.valid() ? 1 : 0;
        const auto pts = cells(kArucos, truth, 1.5, rng);
        const auto noisy = pose::estimatePose(pts, cam);
        const auto seeded = pose::estimatePose(pts, cam, truth);
        noisy_valid += noisy.valid() ? 1 : 0;
        seeded_valid += seeded.valid() ? 1 : 0;
        for (const auto* e : {&noisy, &seeded})
            if (e->valid())
                worst_valid_deg =
                    std::max(worst_valid_deg, pose::rotationAngleDeg(e->camera_from_target.rotation, truth.rotation));
    }
    EXPECT_EQ(clean_valid, 100);
    EXPECT_LT(noisy_valid, 10);
    EXPECT_LT(seeded_valid, 10);
    EXPECT_LT(worst_valid_deg, 3.0);
}

// First-order propagation of the covariance through the docking transform agrees with the
// scatter of the docking output over noise draws, and the pattern's pitch reaches x over the
// target's 300 mm drop.
TEST(PoseValidity, DockingDeviationsMatchTheScatter) {
    std::mt19937 rng(3);
    const auto cam = camera600();
    pose::DockingGeometry g;
    g.camera.position_mm = {250, 0, 300};
    g.target.offset_mm = {0, -300, 400};
    const RigidTransform truth = view(180, 6, 3);
    const pose::DockingOutput exact = pose::dockingOutput(truth, g);
    std::vector<double> dx, dth;
    double sd_x = 0, sd_th = 0;
    const int n = 300;
    for (int i = 0; i < n; ++i) {
        const auto e = pose::estimatePose(cells(kAll, truth, 0.25, rng), cam, truth);
        const pose::DockingOutput d = pose::dockingOutput(e, g);
        dx.push_back(d.x_mm - exact.x_mm);
        dth.push_back(d.theta_deg - exact.theta_deg);
        sd_x += d.x_sd_mm / n;
        sd_th += d.theta_sd_deg / n;
        EXPECT_DOUBLE_EQ(d.x_mm, pose::dockingOutput(e.camera_from_target, g).x_mm);
    }
    auto rms = [](const std::vector<double>& v) {
        double s = 0;
        for (double x : v)
            s += x * x;
        return std::sqrt(s / static_cast<double>(v.size()));
    };
    EXPECT_GT(sd_x, 0.6 * rms(dx));
    EXPECT_LT(sd_x, 1.6 * rms(dx));
    EXPECT_GT(sd_th, 0.6 * rms(dth));
    EXPECT_LT(sd_th, 1.6 * rms(dth));
    EXPECT_GT(sd_x, 0.05); // not a zero covariance passed through
    // From a transform alone there is no uncertainty to report.
    EXPECT_EQ(pose::dockingOutput(truth, g).x_sd_mm, 0);
    pose::DockingLimits tight;
    tight.max_x_sd_mm = sd_x / 10;
    pose::DockingOutput d = pose::dockingOutput(pose::estimatePose(cells(kAll, truth, 0.25, rng), cam), g);
    EXPECT_TRUE(pose::withinLimits(d, pose::DockingLimits{}));
    EXPECT_FALSE(pose::withinLimits(d, tight));
}

namespace {

// A pattern read by the detector (its four cells) or tracked (its two ArUcos), at `truth`.
detect::DetectionResult detectionAt(const RigidTransform& truth, detect::ReadBy by, double noise_px,
                                    std::mt19937& rng) {
    const auto cam = camera600();
    detect::PatternDetection p;
    p.payload = "DAH-pattern";
    p.read_by = by;
    std::normal_distribution<double> n(0, noise_px);
    auto corners = [&](detect::DahCell cell) {
        detect::Corners c = pose::projectCell(cell, truth, cam, 50);
        for (auto& q : c)
            q += cv::Point2f(static_cast<float>(n(rng)), static_cast<float>(n(rng)));
        return c;
    };
    p.aruco_top_right = arucoAt(134, corners(detect::DahCell::TopRight));
    p.aruco_bottom_left = arucoAt(479, corners(detect::DahCell::BottomLeft));
    if (by != detect::ReadBy::Tracked) {
        p.dm_top_left = boxAt(corners(detect::DahCell::TopLeft));
        p.dm_bottom_right = boxAt(corners(detect::DahCell::BottomRight));
    }
    detect::DetectionResult d;
    d.patterns.push_back(p);
    return d;
}

} // namespace

// A read of the pattern's own that lands far from where its track predicts ends the track: the
// pose of that read stands alone (valid on its own evidence), and the next frames continue from it.
TEST(PoseStage, AFreshReadThatDisagreesWithTheTrackEndsIt) {
    std::mt19937 rng(4);
    const auto cam = camera600();
    pose::PoseStage stage;
    for (int f = 0; f < 5; ++f) {
        auto d = detectionAt(view(200 - f), detect::ReadBy::DataMatrix, 0.05, rng);
        const auto poses = stage.poseFrame(f, d, cam, 50);
        ASSERT_TRUE(poses.at(0).pose.valid()) << pose::statusName(poses.at(0).pose.status);
    }
    // The pattern moved 40 mm at once (a bumped camera, a swapped print at another place).
    const RigidTransform moved = view(240);
    auto d = detectionAt(moved, detect::ReadBy::DataMatrix, 0.05, rng);
    const auto poses = stage.poseFrame(5, d, cam, 50);
    ASSERT_TRUE(poses.at(0).pose.valid());
    EXPECT_NE(poses.at(0).pose.seed, pose::PoseSeed::Previous); // posed from this frame alone
    EXPECT_LT(cv::norm(poses.at(0).pose.camera_from_target.translation - moved.translation), 0.5);
    // A tracked read next frame is judged against the new track, not the old one.
    auto tracked = detectionAt(view(240), detect::ReadBy::Tracked, 0.05, rng);
    const auto next = stage.poseFrame(6, tracked, cam, 50);
    ASSERT_EQ(next.size(), 1U);
    EXPECT_TRUE(next[0].pose.valid()) << pose::statusName(next[0].pose.status);
}

// A tracked read (only the two ArUcos, where the track predicts them) whose pose lies further from
// the prediction than the limits is no read: track_disagrees, removed, and the track ends.
TEST(PoseStage, ATrackedReadThatDisagreesIsNoReadAndEndsTheTrack) {
    std::mt19937 rng(5);
    const auto cam = camera600();
    pose::PoseStageOptions o;
    o.tracks.max_disagreement_mm = 5;
    pose::PoseStage stage(o);
    for (int f = 0; f < 3; ++f) {
        auto d = detectionAt(view(200), detect::ReadBy::DataMatrix, 0.05, rng);
        ASSERT_TRUE(stage.poseFrame(f, d, cam, 50).at(0).pose.valid());
    }
    // Its twin within the limits: a tracked read 1 mm off passes.
    auto near = detectionAt(view(201), detect::ReadBy::Tracked, 0.05, rng);
    const auto ok = stage.poseFrame(3, near, cam, 50);
    ASSERT_EQ(ok.size(), 1U);
    EXPECT_TRUE(ok[0].pose.valid());
    auto far = detectionAt(view(215), detect::ReadBy::Tracked, 0.05, rng);
    const auto poses = stage.poseFrame(4, far, cam, 50);
    ASSERT_EQ(poses.size(), 1U);
    EXPECT_EQ(poses[0].pose.status, PoseStatus::TrackDisagrees);
    // The track is gone: the same tracked read again is judged alone (no track to disagree with),
    // and a fresh read starts a new track.
    auto again = detectionAt(view(215), detect::ReadBy::DataMatrix, 0.05, rng);
    EXPECT_TRUE(stage.poseFrame(5, again, cam, 50).at(0).pose.valid());
}

// The docking output is valid only within the docking limits; the limits change live.
TEST(PoseStage, DockingValidityFollowsTheLimits) {
    std::mt19937 rng(6);
    const auto cam = camera600();
    pose::DockingGeometry g;
    g.camera.position_mm = {250, 0, 300};
    g.target.offset_mm = {0, -300, 400};
    pose::PoseStage stage;
    auto d = detectionAt(view(180), detect::ReadBy::DataMatrix, 0.1, rng);
    const auto poses = stage.poseFrame(0, d, cam, 50, g);
    ASSERT_TRUE(poses.at(0).docking.has_value());
    EXPECT_TRUE(poses[0].docking_valid);
    EXPECT_GT(poses[0].docking->x_sd_mm, 0);
    pose::DockingLimits tight;
    tight.max_x_sd_mm = poses[0].docking->x_sd_mm / 4;
    stage.setLimits(pose::ValidityRule{}, tight);
    auto d2 = detectionAt(view(180), detect::ReadBy::DataMatrix, 0.1, rng);
    const auto later = stage.poseFrame(1, d2, cam, 50, g);
    EXPECT_TRUE(later.at(0).pose.valid());
    EXPECT_FALSE(later[0].docking_valid);
    // And the pose rule: a tighter rotation limit makes the same pose uncertain.
    pose::ValidityRule strict;
    strict.max_rotation_sd_deg = 1e-4;
    stage.setLimits(strict, pose::DockingLimits{});
    auto d3 = detectionAt(view(180), detect::ReadBy::DataMatrix, 0.1, rng);
    EXPECT_EQ(stage.poseFrame(2, d3, cam, 50, g).at(0).pose.status, PoseStatus::Uncertain);
}

TEST(ImageQuality, MeasuresWhiteBlackAndNoise) {
    std::mt19937 rng(7);
    for (const double sigma : {1.0, 4.0, 12.0}) {
        cv::Mat img(720, 1280, CV_8UC1);
        std::normal_distribution<double> n(0, sigma);
        for (int y = 0; y < img.rows; ++y) {
            for (int x = 0; x < img.cols; ++x) {
                // Two flat halves (30 and 200) with a sharp edge between: edges do not count as noise.
                const double base = x < img.cols / 2 ? 30 : 200;
                img.at<std::uint8_t>(y, x) = cv::saturate_cast<std::uint8_t>(base + n(rng));
            }
        }
        const detect::ImageQuality q = detect::measureImageQuality(img);
        EXPECT_NEAR(q.noise, sigma, 0.15 * sigma + 0.15) << sigma;
        EXPECT_NEAR(q.white, 200 + 2 * sigma, 1.5 * sigma + 2) << sigma;
        EXPECT_NEAR(q.black, 30 - 2 * sigma, 1.5 * sigma + 2) << sigma;
        EXPECT_NEAR(q.snr(), (q.white - q.black) / q.noise, 1e-9);
    }
    EXPECT_EQ(detect::measureImageQuality(cv::Mat()).white, 0);
    EXPECT_EQ(detect::measureImageQuality(cv::Mat(10, 10, CV_16UC1, cv::Scalar(5))).noise, 0);
    const detect::ImageQuality flat = detect::measureImageQuality(cv::Mat(100, 100, CV_8UC1, cv::Scalar(90)));
    EXPECT_EQ(flat.white, 90);
    EXPECT_LT(flat.noise, 0.2); // a frame without noise: near the floor, finite
    EXPECT_GT(flat.snr(), -1);
}
