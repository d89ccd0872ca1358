#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/pose/pose.hpp"
#include "server/net/reader_result_from_frame.hpp"

using namespace fima;
using namespace fima::server;

namespace {

FrameResult frameWithPattern(std::uint8_t found) {
    FrameResult f;
    f.sequence = (std::uint64_t{1} << 32) + 41; // only the low 32 bits travel
    f.frame.source_sequence = 1234;
    f.frame.wall_time_ns = 1'700'000'000'123'456'789;
    f.frame.capture_time = SteadyClock::time_point(std::chrono::milliseconds(1000));
    f.emitted = f.frame.capture_time + std::chrono::microseconds(12500);
    detect::PatternDetection p;
    p.payload = "ST-042";
    p.id_top_right = 134;
    p.id_bottom_left = 479;
    p.found = found;
    p.read_by = detect::ReadBy::DataMatrix;
    f.detection.patterns.push_back(p);
    f.camera = pose::CameraIntrinsics{}; // posed (without intrinsics no pose is attempted)
    return f;
}

PatternPose validPose() {
    PatternPose pp;
    pp.payload = "ST-042";
    pp.pose.status = pose::PoseStatus::Valid;
    pp.pose.camera_from_target.rotation = pose::rotationFromEuler({10, -20, 30});
    pp.pose.camera_from_target.translation = {12.5, -3.25, 250};
    pp.pose.rms_px = 0.42;
    pp.pose.ambiguous = true;
    return pp;
}

} // namespace

TEST(ReaderResultFromFrame, NoPatternGivesCountersAndTimesOnly) {
    FrameResult f;
    f.sequence = 7;
    f.frame.source_sequence = 9;
    f.frame.wall_time_ns = 5'000'000;
    const auto r = readerResultFromFrame(f);
    EXPECT_EQ(r.sequence, 7U);
    EXPECT_EQ(r.frame_number, 9U);
    EXPECT_EQ(r.capture_time_ms, 5U);
    EXPECT_FALSE(r.pattern_seen);
    EXPECT_FALSE(r.pose_valid);
    EXPECT_EQ(r.read_by, protocol::ReadBy::None);
    EXPECT_EQ(r.id_top_right, -1);
    EXPECT_TRUE(r.payload.empty());
}

TEST(ReaderResultFromFrame, CarriesTheFirstPatternPoseAndDocking) {
    FrameResult f = frameWithPattern(detect::kTopLeftDm | detect::kTopRightAruco | detect::kBottomLeftAruco);
    detect::PatternDetection second;
    second.payload = "OTHER";
    f.detection.patterns.push_back(second);
    PatternPose pp = validPose();
    pp.docking = pose::DockingOutput{};
    pp.docking->x_mm = 400;
    pp.docking->y_mm = -15;
    pp.docking->theta_deg = 2.5;
    pp.docking_valid = true;
    f.poses.push_back(pp);
    f.poses.push_back(PatternPose{});

    const auto r = readerResultFromFrame(f);
    EXPECT_EQ(r.sequence, 41U);
    EXPECT_EQ(r.frame_number, 1234U);
    EXPECT_EQ(r.capture_time_ms, 1'700'000'000'123U);
    EXPECT_NEAR(r.latency_ms, 12.5, 1e-9);
    EXPECT_TRUE(r.pattern_seen);
    EXPECT_EQ(r.payload, "ST-042");
    EXPECT_EQ(r.id_top_right, 134);
    EXPECT_EQ(r.id_bottom_left, 479);
    EXPECT_EQ(r.submarker_mask, 0x0BU);
    EXPECT_EQ(r.read_by, protocol::ReadBy::DataMatrix);
    EXPECT_TRUE(r.pose_valid);
    EXPECT_TRUE(r.pose_ambiguous);
    EXPECT_DOUBLE_EQ(r.x_mm, 12.5);
    EXPECT_DOUBLE_EQ(r.y_mm, -3.25);
    EXPECT_DOUBLE_EQ(r.z_mm, 250);
    EXPECT_NEAR(r.roll_deg, 10, 1e-9);
    EXPECT_NEAR(r.pitch_deg, -20, 1e-9);
    EXPECT_NEAR(r.yaw_deg, 30, 1e-9);
    EXPECT_TRUE(r.docking_valid);
    EXPECT_DOUBLE_EQ(r.dock_x_mm, 400);
    EXPECT_DOUBLE_EQ(r.dock_y_mm, -15);
    EXPECT_DOUBLE_EQ(r.dock_theta_deg, 2.5);
    EXPECT_DOUBLE_EQ(r.rms_px, 0.42);
    EXPECT_EQ(r.pose_status, protocol::kPoseStatusValid);
}

// Why a pose is not valid and how uncertain it is travel whether it is valid or not; without
// intrinsics no pose was attempted (255); the docking output is valid only within its limits.
TEST(ReaderResultFromFrame, CarriesThePosesStatusAndUncertainty) {
    FrameResult f = frameWithPattern(detect::kTopRightAruco | detect::kBottomLeftAruco);
    PatternPose pp = validPose();
    pp.pose.status = pose::PoseStatus::Uncertain;
    pp.pose.points = 8;
    pp.pose.translation_sd = {0.1, 0.2, 1.5};
    pp.pose.rotation_sd_deg = {2.5, 2.25, 0.5};
    f.poses.push_back(pp);
    auto r = readerResultFromFrame(f);
    EXPECT_FALSE(r.pose_valid);
    EXPECT_EQ(r.pose_status, protocol::kPoseStatusUncertain);
    EXPECT_EQ(r.corners, 8);
    EXPECT_DOUBLE_EQ(r.sd_z_mm, 1.5);
    EXPECT_DOUBLE_EQ(r.sd_ry_deg, 2.25);
    EXPECT_EQ(r.x_mm, 0);

    f.poses[0] = validPose();
    f.poses[0].docking = pose::DockingOutput{};
    f.poses[0].docking->x_sd_mm = 3.5;
    f.poses[0].docking_valid = false; // beyond its limits
    r = readerResultFromFrame(f);
    EXPECT_TRUE(r.pose_valid);
    EXPECT_FALSE(r.docking_valid);
    EXPECT_DOUBLE_EQ(r.dock_sd_x_mm, 3.5);
    EXPECT_EQ(r.dock_x_mm, 0);

    f.camera.reset();
    r = readerResultFromFrame(f);
    EXPECT_TRUE(r.pattern_seen);
    EXPECT_FALSE(r.pose_valid);
    EXPECT_EQ(r.pose_status, protocol::kPoseStatusNone);
    f.quality.white = 180;
    f.quality.noise = 2.5;
    r = readerResultFromFrame(f);
    EXPECT_DOUBLE_EQ(r.image_white, 180);
    EXPECT_DOUBLE_EQ(r.image_noise, 2.5);
}

TEST(ReaderResultFromFrame, AnInvalidPoseKeepsItsRmsButNoValues) {
    FrameResult f = frameWithPattern(detect::kTopLeftDm | detect::kTopRightAruco);
    PatternPose pp = validPose();
    pp.pose.status = pose::PoseStatus::HighError;
    pp.pose.rms_px = 4.5;
    pp.docking = pose::DockingOutput{};
    f.poses.push_back(pp);
    const auto r = readerResultFromFrame(f);
    EXPECT_TRUE(r.pattern_seen);
    EXPECT_FALSE(r.pose_valid);
    EXPECT_FALSE(r.pose_ambiguous);
    EXPECT_FALSE(r.docking_valid);
    EXPECT_EQ(r.x_mm, 0);
    EXPECT_DOUBLE_EQ(r.rms_px, 4.5);
}

TEST(ReaderResultFromFrame, NonFiniteValuesAreNotReportedAsValid) {
    FrameResult f = frameWithPattern(detect::kTopLeftDm | detect::kTopRightAruco);
    PatternPose pp = validPose();
    pp.pose.camera_from_target.translation[2] = std::numeric_limits<double>::quiet_NaN();
    f.poses.push_back(pp);
    auto r = readerResultFromFrame(f);
    EXPECT_FALSE(r.pose_valid);
    EXPECT_EQ(r.z_mm, 0);

    f.poses[0] = validPose();
    f.poses[0].docking = pose::DockingOutput{};
    f.poses[0].docking->theta_deg = std::numeric_limits<double>::infinity();
    f.poses[0].docking_valid = true;
    r = readerResultFromFrame(f);
    EXPECT_TRUE(r.pose_valid);
    EXPECT_FALSE(r.docking_valid);
    EXPECT_EQ(r.dock_theta_deg, 0);
}

TEST(ReaderResultFromFrame, ReadByIsTheDetectorsOwnAccount) {
    detect::PatternDetection p;
    EXPECT_EQ(readByOf(p), protocol::ReadBy::None);
    // The found mask does not decide it: a DM-only pattern may be a paper read whose ArUco was
    // dropped as an outlier, and both ArUcos alone are a read only through a registry.
    p.found = detect::kTopLeftDm | detect::kBottomRightDm;
    p.read_by = detect::ReadBy::DataMatrix;
    EXPECT_EQ(readByOf(p), protocol::ReadBy::DataMatrix);
    p.read_by = detect::ReadBy::DataMatrixBox;
    EXPECT_EQ(readByOf(p), protocol::ReadBy::DataMatrixBox);
    p.found = detect::kTopRightAruco | detect::kBottomLeftAruco;
    p.read_by = detect::ReadBy::IdsRegistry;
    EXPECT_EQ(readByOf(p), protocol::ReadBy::IdsRegistry);
    p.read_by = detect::ReadBy::Tracked;
    EXPECT_EQ(readByOf(p), protocol::ReadBy::Tracked);
    p.read_by = detect::ReadBy::None;
    EXPECT_EQ(readByOf(p), protocol::ReadBy::None);
    // The two enums keep the same numbers (the wire carries protocol's).
    for (auto r :
         {detect::ReadBy::None, detect::ReadBy::DataMatrix, detect::ReadBy::DataMatrixBox, detect::ReadBy::IdsRegistry,
          detect::ReadBy::Tracked, detect::ReadBy::JointDataMatrix, detect::ReadBy::RegistrySymbol}) {
        p.read_by = r;
        EXPECT_EQ(static_cast<int>(readByOf(p)), static_cast<int>(r));
    }
}

TEST(ReaderResultFromFrame, UnknownTimesReadZero) {
    FrameResult f;
    f.frame.wall_time_ns = -5;
    f.emitted = f.frame.capture_time - std::chrono::milliseconds(3);
    const auto r = readerResultFromFrame(f);
    EXPECT_EQ(r.capture_time_ms, 0U);
    EXPECT_EQ(r.latency_ms, 0);
}
