#include <gtest/gtest.h>

#include "server/camera/camera_list.hpp"

using namespace fima::server;

namespace {
std::string refusal(const std::vector<std::string>& items, CameraSpecForm form = CameraSpecForm::CommandLine) {
    auto list = parseCameraList(items, form);
    return list ? std::string("accepted") : list.error().message;
}
} // namespace

TEST(CameraList, OneCameraAsTodayIsCameraOne) {
    auto one = parseCameraList({"sim"}, CameraSpecForm::Stored);
    ASSERT_TRUE(one.ok()) << one.error().message;
    ASSERT_EQ(one->size(), 1U);
    EXPECT_EQ((*one)[0].number, 1);
    EXPECT_EQ((*one)[0].name, "camera1");
    EXPECT_EQ((*one)[0].spec, "sim");
    EXPECT_EQ(formatCameraList(*one), "sim");
}

TEST(CameraList, NamedCamerasFromFlagsAndFromOneStoredValueAreNumberedInOrder) {
    auto flags = parseCameraList({"front=/dev/video0", "/recordings/bay2", "side = sim"}, CameraSpecForm::CommandLine);
    ASSERT_TRUE(flags.ok()) << flags.error().message;
    ASSERT_EQ(flags->size(), 3U);
    EXPECT_EQ((*flags)[0].name, "front");
    EXPECT_EQ((*flags)[0].spec, "/dev/video0");
    EXPECT_EQ((*flags)[1].name, "camera2");
    EXPECT_EQ((*flags)[1].spec, "/recordings/bay2");
    EXPECT_EQ((*flags)[2].name, "side");
    EXPECT_EQ((*flags)[2].number, 3);
    EXPECT_EQ(formatCameraList(*flags), "front=/dev/video0;/recordings/bay2;side=sim");

    auto stored = parseCameraList({"front=/dev/video0; rear=replay:/var/lib/fima/rear"}, CameraSpecForm::Stored);
    ASSERT_TRUE(stored.ok()) << stored.error().message;
    ASSERT_EQ(stored->size(), 2U);
    EXPECT_EQ((*stored)[1].name, "rear");
    EXPECT_EQ((*stored)[1].spec, "replay:/var/lib/fima/rear");
    // A path with '=' in it is a SPEC, not a NAME.
    auto path = parseCameraList({"/data/run=3"}, CameraSpecForm::CommandLine);
    ASSERT_TRUE(path.ok());
    EXPECT_EQ((*path)[0].spec, "/data/run=3");
}

TEST(CameraList, BadListsAreRefusedWithTheCameraNamed) {
    EXPECT_NE(refusal({}).find("no camera"), std::string::npos);
    EXPECT_NE(refusal({""}).find("camera 1: no camera given"), std::string::npos);
    EXPECT_NE(refusal({"sim;"}).find("camera 2: no camera given"), std::string::npos);
    EXPECT_NE(refusal({"sim", "sim", "sim", "sim", "sim"}).find("4 at most"), std::string::npos);
    EXPECT_NE(refusal({"a=sim", "a=sim"}).find("camera 2 and camera 1 are both named 'a'"), std::string::npos);
    EXPECT_NE(refusal({"/dev/video0", "x=/dev/video0"}).find("a device streams to one reader"), std::string::npos);
    EXPECT_NE(refusal({"front cam=sim"}).find("camera 1: the name 'front cam'"), std::string::npos);
    EXPECT_NE(refusal({"9lives=sim"}).find("starting with a letter"), std::string::npos);
    EXPECT_NE(refusal({std::string(40, 'n') + "=sim"}).find("1 to 32"), std::string::npos);
    EXPECT_NE(refusal({"front=" + std::string(300, 'a')}).find("longer than 255 bytes"), std::string::npos);
    EXPECT_NE(refusal({"sim\x01"}).find("control character"), std::string::npos);
    // The stored form names replays replay:<path>; the command line also takes the path alone.
    EXPECT_EQ(refusal({"/recordings/bay2"}), "accepted");
    EXPECT_NE(refusal({"/recordings/bay2"}, CameraSpecForm::Stored).find("is not a camera"), std::string::npos);
    EXPECT_NE(refusal({"sim;/etc/passwd"}, CameraSpecForm::Stored).find("camera 2: '/etc/passwd' is not a camera"),
              std::string::npos);
    EXPECT_NE(refusal({"replay:"}, CameraSpecForm::Stored).find("is not a camera"), std::string::npos);
}
