// server/service/camera_selection: the camera and light the service runs with, from the request
// and the stored settings.
#include <gtest/gtest.h>

#include <filesystem>
#include <vector>

#include "server/service/camera_selection.hpp"
#include "tests/support/store_test_support.hpp"

namespace {

using namespace fima::server;
using fima::server::testing::openTestStore;
using fima::server::testing::sampleCalibration;
using fima::server::testing::TempDir;
using fima::server::testing::writeFile;

struct Logged {
    std::vector<std::string> lines;
    SelectionLog log() {
        return [this](EventLevel, const std::string& source, const std::string& message) {
            lines.push_back(source + ": " + message);
        };
    }
};

class CameraSelection : public ::testing::Test {
  protected:
    void SetUp() override {
        store = openTestStore(dir);
        ASSERT_TRUE(store);
    }
    // A replay folder in the test's folder, empty.
    std::string replayFolder() {
        std::string folder = dir.file("recording");
        std::filesystem::create_directories(folder);
        return folder;
    }
    TempDir dir;
    std::unique_ptr<Store> store;
    Logged logged;
};

TEST_F(CameraSelection, EachCameraAtItsOwnStoredSize) {
    ASSERT_TRUE(store->setSettings({{"camera.width", 640}, {"camera.height", 360}}, 2).ok());
    CameraRequest second{"sim"};
    second.number = 2;
    auto two = selectCamera(second, *store, logged.log());
    ASSERT_TRUE(two.ok());
    EXPECT_EQ(two->simulated->model().width, 640);
    auto one = selectCamera({"sim"}, *store, logged.log());
    ASSERT_TRUE(one.ok());
    EXPECT_EQ(one->simulated->model().width, 1280); // camera 1's: the default
}

TEST_F(CameraSelection, TheSimulatedCameraAtTheStoredSizeWithItsLight) {
    ASSERT_TRUE(store->setSettings({{"camera.width", 640}, {"camera.height", 360}}).ok());
    auto setup = selectCamera({"sim"}, *store, logged.log());
    ASSERT_TRUE(setup.ok()) << setup.error().message;
    ASSERT_NE(setup->simulated, nullptr);
    EXPECT_EQ(setup->source.get(), setup->simulated);
    EXPECT_EQ(setup->simulated->model().width, 640); // scaled before anything is rendered
    EXPECT_EQ(setup->simulated->model().height, 360);
    ASSERT_NE(setup->light, nullptr); // light.driver auto: the simulated light with the simulated camera
    EXPECT_EQ(setup->light->id(), "simulated-light");
    EXPECT_EQ(setup->light_driver, "auto");
    EXPECT_FALSE(setup->replay);
    EXPECT_TRUE(setup->light_problem.empty());
    EXPECT_TRUE(logged.lines.empty());
    auto empty = selectCamera({""}, *store, logged.log()); // camera.device empty: the simulation too
    ASSERT_TRUE(empty.ok());
    EXPECT_NE(empty->simulated, nullptr);
}

TEST_F(CameraSelection, AFolderIsAReplayWithItsOwnCalibration) {
    const std::string folder = replayFolder();
    auto plain = selectCamera({folder}, *store, logged.log());
    ASSERT_TRUE(plain.ok()) << plain.error().message;
    EXPECT_TRUE(plain->replay);
    EXPECT_EQ(plain->simulated, nullptr);
    EXPECT_EQ(plain->light, nullptr); // light.driver auto: none without the simulated camera
    EXPECT_FALSE(plain->replay_calibration.has_value());

    writeFile(folder + "/calibration.json", sampleCalibration(900).dump());
    auto calibrated = selectCamera({folder}, *store, logged.log());
    ASSERT_TRUE(calibrated.ok()) << calibrated.error().message;
    ASSERT_TRUE(calibrated->replay_calibration.has_value());
    EXPECT_EQ(*calibrated->replay_calibration, sampleCalibration(900));

    // As the stored camera.device names it (docs/store.md): replay:<path>, the same replay.
    auto stored = selectCamera({"replay:" + folder}, *store, logged.log());
    ASSERT_TRUE(stored.ok()) << stored.error().message;
    EXPECT_TRUE(stored->replay);
    ASSERT_TRUE(stored->replay_calibration.has_value());
    EXPECT_EQ(*stored->replay_calibration, sampleCalibration(900));
}

TEST_F(CameraSelection, AReplaysBadCalibrationIsRefusedWithTheReason) {
    const std::string folder = replayFolder();
    writeFile(folder + "/calibration.json", "{not json");
    auto text = selectCamera({folder}, *store, logged.log());
    ASSERT_FALSE(text.ok());
    EXPECT_NE(text.error().message.find("is not JSON"), std::string::npos) << text.error().message;
    writeFile(folder + "/calibration.json", std::string(100, '[') + std::string(100, ']'));
    auto deep = selectCamera({folder}, *store, logged.log());
    ASSERT_FALSE(deep.ok());
    EXPECT_NE(deep.error().message.find("64"), std::string::npos) << deep.error().message; // the limit named
    writeFile(folder + "/calibration.json", R"({"format": "fima-calibration/1"})");
    auto invalid = selectCamera({folder}, *store, logged.log());
    ASSERT_FALSE(invalid.ok());
    EXPECT_EQ(invalid.error().message.rfind("replay: calibration.json: ", 0), 0U) << invalid.error().message;
}

TEST_F(CameraSelection, AnyOtherNameIsAV4l2DeviceOpenedLater) {
    auto setup = selectCamera({"/dev/video-none"}, *store, logged.log());
    ASSERT_TRUE(setup.ok()) << setup.error().message;
    EXPECT_FALSE(setup->replay);
    EXPECT_EQ(setup->simulated, nullptr);
    EXPECT_FALSE(setup->source->isOpen()); // the capture loop opens it, and retries it
    EXPECT_NE(setup->source->id().find("/dev/video-none"), std::string::npos);
}

TEST_F(CameraSelection, AHardwareLightThatCannotOpenIsAProblemNotAStop) {
    ASSERT_TRUE(store->setSettings({{"light.driver", "gpio"}, {"light.gpio_chip", "gpiochip-none"}}).ok());
    auto setup = selectCamera({"sim"}, *store, logged.log());
    ASSERT_TRUE(setup.ok()) << setup.error().message;
    EXPECT_EQ(setup->light, nullptr);
    EXPECT_EQ(setup->light_driver, "gpio");
    EXPECT_NE(setup->light_problem.find("the reader runs without a fill light"), std::string::npos);
    ASSERT_EQ(logged.lines.size(), 1U);
    EXPECT_EQ(logged.lines[0], "light: " + setup->light_problem);

    // A second camera has its own light settings (docs/store.md): by default none to open, so its
    // simulated camera has the simulated light, and no fault.
    CameraRequest second{"sim"};
    second.number = 2;
    auto other = selectCamera(second, *store, logged.log());
    ASSERT_TRUE(other.ok());
    ASSERT_NE(other->light, nullptr);
    EXPECT_EQ(other->light->id(), "simulated-light");
    EXPECT_EQ(other->light_driver, "auto");
    EXPECT_TRUE(other->light_problem.empty());
    EXPECT_EQ(logged.lines.size(), 1U);
}

TEST_F(CameraSelection, ASimulatedLightWithARealCameraIsWarnedAbout) {
    ASSERT_TRUE(store->setSetting("light.driver", "simulated").ok());
    auto setup = selectCamera({"/dev/video-none"}, *store, logged.log());
    ASSERT_TRUE(setup.ok());
    EXPECT_EQ(setup->light, nullptr);
    ASSERT_EQ(logged.lines.size(), 1U);
    EXPECT_NE(logged.lines[0].find("only the simulated camera sees a simulated light"), std::string::npos);
}

} // namespace
