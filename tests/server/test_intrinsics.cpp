// server/service/intrinsics: which intrinsics the pose uses, and why none when none fit.
#include <gtest/gtest.h>

#include "core/calib/calibration.hpp"
#include "server/service/intrinsics.hpp"
#include "tests/support/store_test_support.hpp"

namespace {

using fima::server::CalibrationRecord;
using fima::server::chooseIntrinsics;
using fima::server::IntrinsicsSources;
using fima::server::testing::sampleCalibration;

CalibrationRecord active(double fx) {
    CalibrationRecord r;
    r.name = "bay 2";
    r.calibration = sampleCalibration(fx); // made for 1280x720
    r.active = true;
    return r;
}

TEST(Intrinsics, TheActiveCalibrationForTheCamerasSize) {
    IntrinsicsSources s;
    s.active = active(1000);
    s.image_size = cv::Size(1280, 720);
    const auto c = chooseIntrinsics(s);
    ASSERT_TRUE(c.camera.has_value());
    EXPECT_DOUBLE_EQ(c.camera->matrix(0, 0), 1000);
    EXPECT_EQ(c.camera->distortion.size(), 5U);
    EXPECT_EQ(c.image_size, cv::Size(1280, 720));
    EXPECT_EQ(c.calibration_file, sampleCalibration(1000));
    EXPECT_TRUE(c.problem.empty());
    EXPECT_FALSE(c.mismatch);
}

TEST(Intrinsics, ACalibrationForAnotherSizeGivesNoPoseAndSaysWhy) {
    IntrinsicsSources s;
    s.active = active(1000);
    s.image_size = cv::Size(640, 480);
    s.simulated = fima::sim::CameraModel{}; // the model does not stand in for a calibration refused
    const auto c = chooseIntrinsics(s);
    EXPECT_FALSE(c.camera.has_value());
    EXPECT_FALSE(c.calibration_file.has_value());
    EXPECT_TRUE(c.mismatch);
    EXPECT_EQ(c.problem, "the active calibration 'bay 2' was made for 1280x720, the camera delivers 640x480: no pose "
                         "until a calibration for 640x480 is activated");
}

TEST(Intrinsics, AnUnusableCalibrationIsNamed) {
    IntrinsicsSources s;
    s.active = active(1000);
    s.active->calibration["camera_matrix"] = "not a matrix";
    const auto c = chooseIntrinsics(s);
    EXPECT_FALSE(c.camera.has_value());
    EXPECT_FALSE(c.mismatch);
    EXPECT_EQ(c.problem.rfind("the active calibration 'bay 2' is unusable: ", 0), 0U) << c.problem;
}

TEST(Intrinsics, AReplaysOwnCalibrationWinsOverTheStores) {
    IntrinsicsSources s;
    s.replay_calibration = sampleCalibration(777);
    s.active = active(1000);
    s.image_size = cv::Size(640, 480); // a replay's frames are what they are
    const auto c = chooseIntrinsics(s);
    ASSERT_TRUE(c.camera.has_value());
    EXPECT_DOUBLE_EQ(c.camera->matrix(0, 0), 777);
    EXPECT_FALSE(c.mismatch);
}

TEST(Intrinsics, TheSimulatedCamerasModelWithoutACalibration) {
    IntrinsicsSources s;
    fima::sim::CameraModel model;
    model.width = 640;
    model.height = 360;
    model.fx = model.fy = 300;
    s.simulated = model;
    const auto c = chooseIntrinsics(s);
    ASSERT_TRUE(c.camera.has_value());
    EXPECT_DOUBLE_EQ(c.camera->matrix(0, 0), 300);
    EXPECT_EQ(c.image_size, cv::Size(640, 360));
    ASSERT_TRUE(c.calibration_file.has_value());
    auto back = fima::calib::calibrationFromJson(*c.calibration_file); // a file a replay can use
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_EQ(back->image_size, cv::Size(640, 360));
}

TEST(Intrinsics, NothingToPoseWithIsSaid) {
    const auto c = chooseIntrinsics({});
    EXPECT_FALSE(c.camera.has_value());
    EXPECT_EQ(c.problem, "no active calibration: patterns are read without pose");
}

} // namespace
