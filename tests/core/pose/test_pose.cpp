// Pose estimation: IPPE + robust LM, the planar ambiguity, temporal seeding, the docking frames.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <nlohmann/json.hpp>

#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/pose/docking.hpp"
#include "core/pose/pattern_points.hpp"
#include "core/pose/pose.hpp"
#include "core/pose/pose_json.hpp"
#include "core/pose/pose_tracker.hpp"
#include "core/sim/scene.hpp"

using namespace fima;
using pose::Correspondences;
using pose::RigidTransform;

namespace {

pose::CameraIntrinsics camera900() {
    pose::CameraIntrinsics c;
    c.matrix = {900, 0, 639.5, 0, 900, 359.5, 0, 0, 1};
    return c;
}

RigidTransform fromSim(const sim::Pose& p) { return {p.rotation, p.translation}; }

// The estimator's mechanics without the validity rule (tests/core/pose/test_pose_validity.cpp tests
// the rule): every solution that converged in front of the camera is "valid".
pose::PoseOptions anyPose() {
    pose::PoseOptions o;
    o.validity = pose::anySolvedPose();
    return o;
}

// The 16 sub-marker corners of a 50 mm DAH (a square grid of 4x4 corner rows is enough here).
std::vector<cv::Point3d> dahObjectPoints(double size_mm = 50) {
    const double u = size_mm / 17;
    std::vector<cv::Point3d> pts;
    for (double y0 : {8.5, -0.5}) {
        for (double x0 : {-8.5, 0.5}) {
            pts.emplace_back(x0 * u, y0 * u, 0);
            pts.emplace_back((x0 + 8) * u, y0 * u, 0);
            pts.emplace_back((x0 + 8) * u, (y0 - 8) * u, 0);
            pts.emplace_back(x0 * u, (y0 - 8) * u, 0);
        }
    }
    return pts;
}

Correspondences project(const std::vector<cv::Point3d>& object, const pose::CameraIntrinsics& cam,
                        const RigidTransform& truth, double noise_px, std::mt19937& rng) {
    Correspondences c;
    c.object = object;
    cv::Matx33d r = truth.rotation;
    cv::Vec3d rvec;
    cv::Rodrigues(r, rvec);
    cv::projectPoints(object, rvec, truth.translation, cam.matrix, cam.distortion, c.image);
    std::normal_distribution<double> n(0, noise_px);
    for (auto& p : c.image)
        p += cv::Point2d(n(rng), n(rng));
    return c;
}

double translationError(const RigidTransform& a, const RigidTransform& b) {
    return cv::norm(a.translation - b.translation);
}

} // namespace

TEST(Pose, EulerRoundTripAndConvention) {
    const pose::EulerDeg e{10, -20, 30};
    const auto back = pose::eulerFromRotation(pose::rotationFromEuler(e));
    EXPECT_NEAR(back.roll, 10, 1e-9);
    EXPECT_NEAR(back.pitch, -20, 1e-9);
    EXPECT_NEAR(back.yaw, 30, 1e-9);
    // Yaw alone turns x towards y (counter-clockwise about z).
    const cv::Vec3d x = pose::rotationFromEuler({0, 0, 90}) * cv::Vec3d(1, 0, 0);
    EXPECT_NEAR(x[1], 1, 1e-12);
    EXPECT_NEAR(pose::rotationAngleDeg(pose::rotationFromEuler({0, 0, 0}), pose::rotationFromEuler({0, 0, 25})), 25,
                1e-9);
}

TEST(Pose, RecoversExactPosesWithDistortion) {
    std::mt19937 rng(1);
    auto cam = camera900();
    cam.distortion = {-0.12, 0.05, 0.001, -0.0005, 0};
    for (double d : {50.0, 120.0, 250.0}) {
        for (double yaw : {-50.0, -15.0, 0.0, 30.0, 55.0}) {
            const RigidTransform truth = fromSim(sim::facingPose(d, yaw, 0.4 * yaw, 17, {3, -2}));
            const auto pts = project(dahObjectPoints(), cam, truth, 0.0, rng);
            const auto est = pose::estimatePose(pts, cam);
            ASSERT_TRUE(est.valid()) << pose::statusName(est.status);
            EXPECT_LT(translationError(est.camera_from_target, truth), 1e-6 * d) << d << " " << yaw;
            EXPECT_LT(pose::rotationAngleDeg(est.camera_from_target.rotation, truth.rotation), 1e-6);
            EXPECT_LT(est.rms_px, 1e-6);
            EXPECT_EQ(est.points, 16);
        }
    }
}

TEST(Pose, StandardDeviationsMatchTheScatter) {
    // The LM covariance should predict the spread of the estimates over noise draws.
    std::mt19937 rng(7);
    const auto cam = camera900();
    const RigidTransform truth = fromSim(sim::facingPose(200, 25, -10, 5));
    std::vector<double> tx, rx_deg;
    double predicted_tx = 0;
    for (int i = 0; i < 300; ++i) {
        const auto est = pose::estimatePose(project(dahObjectPoints(), cam, truth, 0.3, rng), cam, truth);
        ASSERT_TRUE(est.valid());
        tx.push_back(est.camera_from_target.translation[0] - truth.translation[0]);
        predicted_tx += est.translation_sd[0] / 300;
    }
    double var = 0;
    for (double v : tx)
        var += v * v / static_cast<double>(tx.size());
    const double actual = std::sqrt(var);
    EXPECT_GT(predicted_tx, 0.6 * actual);
    EXPECT_LT(predicted_tx, 1.6 * actual);
}

TEST(Pose, HuberWeightsResistAPulledCorner) {
    std::mt19937 rng(3);
    const auto cam = camera900();
    const RigidTransform truth = fromSim(sim::facingPose(150, 20, 5, 0));
    auto pts = project(dahObjectPoints(), cam, truth, 0.1, rng);
    pts.image[5] += cv::Point2d(7, -4); // an occluder pulled one corner
    pose::PoseOptions plain;
    plain.huber_px = 0;
    const auto robust = pose::estimatePose(pts, cam, std::nullopt);
    const auto ls = pose::estimatePose(pts, cam, std::nullopt, plain);
    ASSERT_TRUE(robust.valid());
    ASSERT_TRUE(ls.valid());
    EXPECT_EQ(robust.outliers, 1);
    EXPECT_LT(translationError(robust.camera_from_target, truth), 0.5 * translationError(ls.camera_from_target, truth));
    EXPECT_LT(translationError(robust.camera_from_target, truth), 0.3);
}

TEST(Pose, InvalidInputsAreReportedNotThrown) {
    const auto cam = camera900();
    Correspondences few;
    few.object = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    few.image = {{1, 1}, {2, 1}, {1, 2}};
    EXPECT_EQ(pose::estimatePose(few, cam).status, pose::PoseStatus::TooFewPoints);
    Correspondences collinear;
    collinear.object = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {3, 0, 0}};
    collinear.image = {{1, 1}, {2, 1}, {3, 1}, {4, 1}};
    EXPECT_FALSE(pose::estimatePose(collinear, cam).valid());
    Correspondences mismatched = few;
    mismatched.object.emplace_back(1, 1, 0);
    EXPECT_EQ(pose::estimatePose(mismatched, cam).status, pose::PoseStatus::TooFewPoints);
    // Image points that no plane explains: a high reprojection error, flagged invalid.
    Correspondences scrambled;
    scrambled.object = dahObjectPoints();
    for (std::size_t i = 0; i < scrambled.object.size(); ++i)
        scrambled.image.emplace_back(300 + 97.0 * static_cast<double>((i * 7) % 16),
                                     200 + 53.0 * static_cast<double>((i * 5) % 16));
    const auto est = pose::estimatePose(scrambled, cam);
    EXPECT_FALSE(est.valid());
}

// A 50 mm pattern far away (1.5 m: 30 px) and tilted, with noisy corners: the two IPPE branches
// (mirror tilts, ~44 degrees apart here) fit about equally well, and without history the noise
// often picks the mirror.
TEST(Pose, AmbiguityIsReportedAndThePreviousPoseDecidesIt) {
    std::mt19937 rng(11);
    const auto cam = camera900();
    const RigidTransform truth = fromSim(sim::facingPose(1500, 20, 10, 0));
    const auto exact = pose::estimatePose(project(dahObjectPoints(), cam, truth, 0.0, rng), cam);
    ASSERT_TRUE(exact.valid());
    ASSERT_TRUE(exact.alternative.has_value());
    const cv::Matx33d mirror = exact.alternative->rotation;
    ASSERT_GT(pose::rotationAngleDeg(mirror, truth.rotation), 30);
    auto flipped = [&](const pose::PoseEstimate& e) {
        return pose::rotationAngleDeg(e.camera_from_target.rotation, mirror) <
               pose::rotationAngleDeg(e.camera_from_target.rotation, truth.rotation);
    };
    int flipped_alone = 0, flipped_seeded = 0, ambiguous = 0, worse_taken = 0;
    for (int i = 0; i < 200; ++i) {
        const auto pts = project(dahObjectPoints(), cam, truth, 0.3, rng);
        const auto alone = pose::estimatePose(pts, cam, std::nullopt, anyPose());
        const auto seeded = pose::estimatePose(pts, cam, truth, anyPose());
        ASSERT_TRUE(alone.valid());
        ASSERT_TRUE(seeded.valid());
        // Under the reader's rule neither is valid: the frame cannot tell the branches apart (or,
        // at 1.5 m, its deviations are too large), whatever the history says.
        EXPECT_FALSE(pose::estimatePose(pts, cam, truth).valid());
        ambiguous += alone.ambiguous ? 1 : 0;
        flipped_alone += flipped(alone) ? 1 : 0;
        flipped_seeded += flipped(seeded) ? 1 : 0;
        if (seeded.ambiguous && seeded.rms_px > seeded.alternative_rms_px) ++worse_taken;
        if (alone.ambiguous) { EXPECT_GT(alone.alternative_angle_deg, 30); }
    }
    EXPECT_GT(ambiguous, 150);
    EXPECT_GT(flipped_alone, 20); // the branch the data prefer is often the mirror
    EXPECT_EQ(flipped_seeded, 0); // the previous pose keeps the true branch ...
    EXPECT_GT(worse_taken, 20);   // ... even where it fits a little worse
}

// A far pattern (0.9 m: 50 px) turning through face-on, yaw -25 to +25 degrees, with noisy
// corners: untracked estimates often land on the mirror branch (10-40 degrees off); the tracker
// never does. (Frame-to-frame differences of a few degrees remain: that is the noise at 50 px.)
TEST(Pose, TrackerGivesNoFlipThroughAFaceOnPhase) {
    std::mt19937 rng(5);
    const auto cam = camera900();
    pose::TrackerOptions options;
    options.pose = anyPose();
    pose::PoseTracker tracker(options);
    int wrong_tracked = 0, wrong_alone = 0, ambiguous = 0;
    for (int k = 0; k <= 500; ++k) {
        const RigidTransform truth = fromSim(sim::facingPose(900, -25 + 0.1 * k, 10, 0));
        const auto pts = project(dahObjectPoints(), cam, truth, 0.3, rng);
        const auto tracked = tracker.update("DAH-pattern", k, pts, cam);
        const auto alone = pose::estimatePose(pts, cam, std::nullopt, anyPose());
        ASSERT_TRUE(tracked.valid());
        ambiguous += tracked.ambiguous ? 1 : 0;
        if (pose::rotationAngleDeg(tracked.camera_from_target.rotation, truth.rotation) > 10) ++wrong_tracked;
        if (pose::rotationAngleDeg(alone.camera_from_target.rotation, truth.rotation) > 10) ++wrong_alone;
        if (k > 0 && tracked.ambiguous) { EXPECT_EQ(tracked.seed, pose::PoseSeed::Previous) << k; }
    }
    EXPECT_GT(ambiguous, 300);
    EXPECT_GT(wrong_alone, 20);
    EXPECT_EQ(wrong_tracked, 0);
}

TEST(Pose, TrackerSeedsOnlyFromRecentFramesOfTheSameKey) {
    std::mt19937 rng(2);
    const auto cam = camera900();
    const RigidTransform truth = fromSim(sim::facingPose(200, 10, 0, 0));
    pose::TrackerOptions o;
    o.max_gap_frames = 5;
    pose::PoseTracker tracker(o);
    const auto pts = project(dahObjectPoints(), cam, truth, 0.1, rng);
    ASSERT_TRUE(tracker.update("A", 10, pts, cam).valid());
    EXPECT_TRUE(tracker.seedFor("A", 12).has_value());
    EXPECT_FALSE(tracker.seedFor("B", 12).has_value());
    EXPECT_FALSE(tracker.seedFor("A", 16).has_value());
    EXPECT_EQ(tracker.update("A", 12, pts, cam).seed, pose::PoseSeed::Previous);
    // A frame index going backwards starts a new sequence.
    EXPECT_NE(tracker.update("A", 3, pts, cam).seed, pose::PoseSeed::Previous);
}

// The whole chain on rendered frames: detector corners -> pose, against the renderer's truth.
TEST(Pose, RecoversRenderedPosesFromDetections) {
    marker::MarkerRequest r;
    r.payload = "DAH-pattern";
    const auto m = marker::buildMarker(r).value();
    sim::CameraModel sc;
    sc.fx = sc.fy = 900;
    const auto cam = camera900();
    int n = 0;
    for (int i = 0; i < 12; ++i) {
        const double d = 80 + 15.0 * i, yaw = (i % 5) * 12.0 - 24, pitch = (i % 3) * 10.0 - 10;
        const sim::Pose truth = sim::facingPose(d, yaw, pitch, i * 29.0, {(i % 3) * 5.0 - 5, (i % 2) * 4.0 - 2});
        sim::SceneOptions so;
        so.seed = static_cast<std::uint32_t>(i + 1);
        so.blur_sigma_px = 0.7;
        so.noise_sigma = 2;
        const auto scene = sim::renderScene(m, sc, truth, so);
        ASSERT_TRUE(scene.ok()) << scene.error().message;
        const auto res = detect::detect(scene->image);
        ASSERT_EQ(res.patterns.size(), 1U) << "frame " << i;
        for (auto set : {pose::CornerSet::AllFound, pose::CornerSet::OuterOnly}) {
            const auto est =
                pose::estimatePose(pose::patternCorrespondences(res.patterns[0], 50, set), cam, std::nullopt,
                                   set == pose::CornerSet::AllFound ? pose::PoseOptions{} : anyPose());
            ASSERT_TRUE(est.valid()) << pose::statusName(est.status);
            // The paper's 4 outer corners are too few for the reader's rule.
            if (set == pose::CornerSet::OuterOnly) {
                EXPECT_EQ(pose::estimatePose(pose::patternCorrespondences(res.patterns[0], 50, set), cam).status,
                          pose::PoseStatus::FewCorners);
            }
            const double terr = translationError(est.camera_from_target, fromSim(truth));
            const double rerr = pose::rotationAngleDeg(est.camera_from_target.rotation, truth.rotation);
            if (set == pose::CornerSet::AllFound) {
                EXPECT_EQ(est.points, 16);
                EXPECT_LT(est.rms_px, 0.5);
                EXPECT_LT(terr, 0.004 * d) << "frame " << i;
                EXPECT_LT(rerr, 1.0) << "frame " << i;
            }
        }
        ++n;
    }
    EXPECT_EQ(n, 12);
}

TEST(Docking, DefaultGeometryHeadOn) {
    pose::DockingGeometry g;
    g.target.offset_mm = {0, 0, 400}; // docked 400 mm in front of the pattern
    // Camera 1000 mm in front of the pattern, looking at it head-on.
    const RigidTransform cam_from_pattern{cv::Matx33d(1, 0, 0, 0, -1, 0, 0, 0, -1), {0, 0, 1000}};
    const auto out = pose::dockingOutput(cam_from_pattern, g);
    EXPECT_NEAR(out.x_mm, 600, 1e-9);
    EXPECT_NEAR(out.y_mm, 0, 1e-9);
    EXPECT_NEAR(out.theta_deg, 0, 1e-9);
    EXPECT_NEAR(out.tilt_deg, 0, 1e-9);
}

TEST(Docking, SignsFollowREP103) {
    pose::DockingGeometry g;
    g.camera.position_mm = {200, 0, 300}; // camera 200 mm ahead of the base origin, 300 mm up
    g.target.offset_mm = {0, -300, 0};    // pattern 300 mm above the floor, dock at its face
    // The pattern 1000 mm ahead of the camera and 100 mm to the robot's left (image left: -x).
    const RigidTransform head_on{cv::Matx33d(1, 0, 0, 0, -1, 0, 0, 0, -1), {-100, 0, 1000}};
    auto out = pose::dockingOutput(head_on, g);
    EXPECT_NEAR(out.x_mm, 1200, 1e-9);
    EXPECT_NEAR(out.y_mm, 100, 1e-9);
    EXPECT_NEAR(out.z_mm, 0, 1e-9);
    EXPECT_NEAR(out.theta_deg, 0, 1e-9);
    // The robot turned 10 degrees to its right (clockwise): the target now lies 10 degrees
    // counter-clockwise of its heading, so theta is +10.
    g.camera.position_mm = {0, 0, 300};
    const RigidTransform base_from_cam = pose::baseFromCamera(g.camera);
    const RigidTransform base_from_pattern_world{pose::rotationFromEuler({0, 0, 10}) *
                                                     cv::Matx33d(0, 0, -1, -1, 0, 0, 0, 1, 0),
                                                 pose::rotationFromEuler({0, 0, 10}) * cv::Vec3d(1000, 0, 300)};
    out = pose::dockingOutput(base_from_cam.inverse() * base_from_pattern_world, g);
    EXPECT_NEAR(out.theta_deg, 10, 1e-9);
    EXPECT_GT(out.y_mm, 0);
    // A camera pitched down by 20 degrees is compensated by its mounting.
    pose::DockingGeometry tilted = g;
    tilted.camera.orientation_deg.pitch = 20;
    const RigidTransform cam_from_pattern =
        pose::baseFromCamera(tilted.camera).inverse() *
        RigidTransform{cv::Matx33d(0, 0, -1, -1, 0, 0, 0, 1, 0), cv::Vec3d(1000, 50, 300)};
    out = pose::dockingOutput(cam_from_pattern, tilted);
    EXPECT_NEAR(out.x_mm, 1000, 1e-9);
    EXPECT_NEAR(out.y_mm, 50, 1e-9);
    EXPECT_NEAR(out.tilt_deg, 0, 1e-9);
}

TEST(Docking, GeometryJsonRoundTripAndValidation) {
    pose::DockingGeometry g;
    g.camera.position_mm = {120, -15, 310};
    g.camera.orientation_deg = {0.5, 12, -3};
    g.target = {{10, -300, 450}, 2.5};
    const auto back = pose::dockingGeometryFromJson(pose::toJson(g));
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_EQ(back->camera.position_mm, g.camera.position_mm);
    EXPECT_EQ(back->camera.orientation_deg.pitch, 12);
    EXPECT_EQ(back->target.offset_mm, g.target.offset_mm);
    EXPECT_EQ(back->target.yaw_deg, 2.5);
    EXPECT_TRUE(pose::dockingGeometryFromJson(nlohmann::json::object()).ok()); // all defaults
    for (const char* bad :
         {R"([1,2])", R"({"camera":{"position_mm":[1,2]}})", R"({"camera":{"position_mm":[1,2,"x"]}})",
          R"({"camera":{"orientation_deg":{"pitch":95}}})", R"({"target":{"yaw_deg":"left"}})",
          R"({"target":{"offset_mm":[1e9,0,0]}})", R"({"camera":7})"}) {
        const auto r = pose::dockingGeometryFromJson(nlohmann::json::parse(bad));
        EXPECT_FALSE(r.ok()) << bad;
        if (!r.ok()) { EXPECT_NE(r.error().message.find("docking"), std::string::npos) << r.error().message; }
    }
}

TEST(PoseJson, ReportsTheEstimateAndOmitsWhatIsNotThere) {
    std::mt19937 rng(9);
    const auto cam = camera900();
    const RigidTransform truth = fromSim(sim::facingPose(200, 10, 5, 30));
    const auto est = pose::estimatePose(project(dahObjectPoints(), cam, truth, 0.1, rng), cam);
    const auto j = pose::poseJson(est);
    EXPECT_EQ(j.at("status"), "valid");
    EXPECT_TRUE(j.at("valid").get<bool>());
    EXPECT_NEAR(j.at("translation_mm").at(2).get<double>(), truth.translation[2], 0.5);
    EXPECT_NEAR(j.at("euler_deg").at("yaw").get<double>(), est.euler.yaw, 1e-12);
    EXPECT_EQ(j.at("points"), 16);
    EXPECT_GT(j.at("translation_sd_mm").at(0).get<double>(), 0);
    EXPECT_EQ(j.at("seed"), "ippe");
    const auto none = pose::poseJson(pose::estimatePose({}, cam));
    EXPECT_EQ(none.at("status"), "too_few_points");
    EXPECT_FALSE(none.contains("translation_mm"));
    const auto d = pose::dockingJson(pose::dockingOutput(truth, {}));
    for (const char* k : {"x_mm", "y_mm", "theta_deg", "z_mm", "tilt_deg"})
        EXPECT_TRUE(d.contains(k)) << k;
}
