// web/api/calibration_wizard: the wizard's state without HTTP (docs/calibration.md).
#include <gtest/gtest.h>

#include "tests/support/board_views.hpp"
#include "tests/support/sanitizers.hpp"
#include "web/api/calibration_wizard.hpp"

using fima::web::CalibrationWizard;

namespace {

// OpenCV's parallel_for_ (TBB workers, inside the board detection and the calibration)
// synchronises inside uninstrumented libraries, where ThreadSanitizer sees only races: under it,
// OpenCV runs on the calling thread (as in test_web_api.cpp).
class OpenCvOnTheCallingThreadUnderTsan : public ::testing::Environment {
  public:
    void SetUp() override {
#if FIMA_TEST_TSAN
        cv::setNumThreads(0);
#endif
    }
};
[[maybe_unused]] const auto* const kEnvironment =
    ::testing::AddGlobalTestEnvironment(new OpenCvOnTheCallingThreadUnderTsan);

} // namespace

TEST(CalibrationWizard, ViewsAreDetectedKeptAndCalibrated) {
    const auto spec = fima::calib::BoardSpec{};
    auto views = fima::testing::syntheticViews(spec, fima::testing::trueCamera(), 8, 5);
    ASSERT_EQ(views.views.size(), 8U);
    CalibrationWizard wizard;
    wizard.start(spec);
    EXPECT_FALSE(wizard.compute().ok()) << "no views";
    EXPECT_FALSE(wizard.resultFile());
    std::vector<int> ids;
    for (const auto& view : views.views) {
        auto id = wizard.addView(view.image.clone(), view.name);
        ASSERT_TRUE(id.ok()) << id.error().message;
        ids.push_back(*id);
    }
    EXPECT_EQ(ids.front(), 1);
    EXPECT_EQ(ids.back(), 8);
    auto state = wizard.state();
    ASSERT_EQ(state["views"].size(), 8U);
    EXPECT_EQ(state["board"], fima::calib::formatBoardSpec(spec));
    EXPECT_GT(state["views"][0]["corners"], 8);
    EXPECT_FALSE(state.contains("result"));

    // A view of another size is refused and changes nothing.
    auto other = wizard.addView(cv::Mat(100, 100, CV_8UC1, cv::Scalar(128)), "small");
    ASSERT_FALSE(other.ok());
    EXPECT_NE(other.error().message.find("size of the first"), std::string::npos) << other.error().message;
    EXPECT_FALSE(wizard.deleteView(999));

    auto kept = wizard.compute();
    ASSERT_TRUE(kept.ok()) << kept.error().message;
    EXPECT_TRUE(*kept);
    state = wizard.state();
    ASSERT_TRUE(state.contains("result"));
    EXPECT_NEAR(state["result"]["fx"].get<double>(), 910, 10);
    EXPECT_TRUE(state["views"][0].contains("used"));
    const auto file = wizard.resultFile();
    ASSERT_TRUE(file);
    EXPECT_EQ((*file)["format"], "fima-calibration/1");

    // A change of the views forgets the result; starting over forgets the views.
    EXPECT_TRUE(wizard.deleteView(ids[3]));
    EXPECT_FALSE(wizard.resultFile());
    EXPECT_EQ(wizard.state()["views"].size(), 7U);
    wizard.start(spec);
    EXPECT_TRUE(wizard.state()["views"].empty());
}

TEST(CalibrationWizard, HoldsItsMostViews) {
    const auto spec = fima::calib::BoardSpec{};
    auto views = fima::testing::syntheticViews(spec, fima::testing::trueCamera(), 3, 7);
    ASSERT_EQ(views.views.size(), 3U);
    CalibrationWizard wizard(2);
    wizard.start(spec);
    EXPECT_TRUE(wizard.addView(views.views[0].image.clone(), "a").ok());
    EXPECT_TRUE(wizard.addView(views.views[1].image.clone(), "b").ok());
    auto third = wizard.addView(views.views[2].image.clone(), "c");
    ASSERT_FALSE(third.ok());
    EXPECT_EQ(third.error().message, "the wizard holds 2 views at most: delete some");
    EXPECT_EQ(wizard.state()["views"].size(), 2U);
}

// A capture with no board in view, or too little of it, is refused with the reason (it was kept
// as "view captured: 0 corners"); the views are as they were.
TEST(CalibrationWizard, AViewWithoutTheBoardIsRefused) {
    const auto spec = fima::calib::BoardSpec{};
    auto views = fima::testing::syntheticViews(spec, fima::testing::trueCamera(), 1, 3);
    ASSERT_EQ(views.views.size(), 1U);
    CalibrationWizard wizard;
    wizard.start(spec);
    ASSERT_TRUE(wizard.addView(views.views[0].image.clone(), "board").ok());
    const cv::Mat& image = views.views[0].image;
    auto blank = wizard.addView(cv::Mat(image.size(), CV_8UC1, cv::Scalar(90)), "blank");
    ASSERT_FALSE(blank.ok());
    EXPECT_EQ(blank.error().message, "the board is not in view (no ChArUco corner found): the view is not added");
    const auto state = wizard.state();
    ASSERT_EQ(state["views"].size(), 1U);
    EXPECT_GE(state["views"][0]["corners"].get<int>(), 8);
}
