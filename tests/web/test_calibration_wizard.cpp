// web/api/calibration_wizard: the wizard's state without HTTP, its thumbnails and the verdict on
// its result (docs/calibration.md); and the wizard's routes that serve them (web/api/calibrations),
// called through a Router alone, without a socket.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "server/store/store.hpp"
#include "tests/support/board_views.hpp"
#include "tests/support/sanitizers.hpp"
#include "tests/support/store_test_support.hpp"
#include "web/api/api_context.hpp"
#include "web/api/calibration_wizard.hpp"
#include "web/api/calibrations.hpp"
#include "web/authenticator.hpp"
#include "web/router.hpp"

using fima::calib::CameraCalibration;
using fima::calib::Coverage;
using fima::web::calibrationVerdict;
using fima::web::CalibrationWizard;
using fima::web::sparseRegions;
using fima::web::VerdictGrade;
using nlohmann::json;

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

namespace {

cv::Mat decodeJpeg(const std::string& bytes) {
    return cv::imdecode(std::vector<unsigned char>(bytes.begin(), bytes.end()), cv::IMREAD_COLOR);
}

// A coverage grid of `columns` x `rows` with corners in every cell for which `reached(row, col)`.
template <class F>
Coverage grid(int columns, int rows, F reached) {
    Coverage c;
    c.columns = columns;
    c.rows = rows;
    int touched = 0;
    for (int r = 0; r < rows; ++r) {
        for (int col = 0; col < columns; ++col) {
            const bool yes = reached(r, col);
            c.corners_per_cell.push_back(yes ? 3 : 0);
            touched += yes ? 1 : 0;
        }
    }
    c.fraction = static_cast<double>(touched) / (columns * rows);
    return c;
}

// A calibration's result as the verdict reads it: `used` views used of `used + 1`, the RMS, the
// coverage, fx 900 with its standard deviation.
CameraCalibration result(double rms_px, const Coverage& coverage, int used, double fx_sd = 0.9) {
    CameraCalibration c;
    c.image_size = {1280, 720};
    c.camera_matrix = {900, 0, 640, 0, 900, 360, 0, 0, 1};
    c.rms_px = rms_px;
    c.coverage = coverage;
    for (int i = 1; i <= used; ++i)
        c.views.push_back({"view " + std::to_string(i), 20, 40, true, "", rms_px * (i == 3 ? 1.5 : 1.0)});
    c.views.push_back({"view " + std::to_string(used + 1), 0, 0, false, "no board marker found", 0});
    c.std_dev = fima::calib::IntrinsicsStdDev{fx_sd, fx_sd, 1, 1, {}};
    return c;
}

} // namespace

TEST(CalibrationWizard, ThumbnailsFitTheirSquareAndShowTheCorners) {
    cv::Mat gray(720, 1280, CV_8UC1, cv::Scalar(100));
    const std::vector<cv::Point2f> corners{{640, 360}, {100.5F, 600.25F}};
    const cv::Mat thumb = decodeJpeg(fima::web::thumbnailJpeg(gray, corners));
    ASSERT_FALSE(thumb.empty());
    EXPECT_EQ(thumb.cols, fima::web::kThumbnailMaxSide);
    EXPECT_EQ(thumb.rows, 135); // the aspect kept
    // The corners are green dots where they are, scaled; elsewhere the image's grey.
    const auto green = [&](double x, double y) {
        const cv::Vec3b& p = thumb.at<cv::Vec3b>(static_cast<int>(y), static_cast<int>(x));
        return p[1] > 150 && p[0] < 100 && p[2] < 100;
    };
    EXPECT_TRUE(green(640.5 * 240 / 1280, 360.5 * 240 / 1280));
    EXPECT_TRUE(green(101 * 240 / 1280.0, 600.75 * 240 / 1280));
    EXPECT_FALSE(green(10, 10));
    EXPECT_NEAR(thumb.at<cv::Vec3b>(10, 10)[1], 100, 8);

    // A portrait image fits by its height; a small one is not enlarged; an empty one has none.
    const cv::Mat tall = decodeJpeg(fima::web::thumbnailJpeg(cv::Mat(1000, 500, CV_8UC1, cv::Scalar(0)), {}));
    EXPECT_EQ(tall.rows, 240);
    EXPECT_EQ(tall.cols, 120);
    const cv::Mat small = decodeJpeg(fima::web::thumbnailJpeg(cv::Mat(60, 90, CV_8UC1, cv::Scalar(0)), {}));
    EXPECT_EQ(small.cols, 90);
    EXPECT_EQ(small.rows, 60);
    EXPECT_TRUE(fima::web::thumbnailJpeg(cv::Mat(), corners).empty());
}

// Each view keeps its thumbnail and corners; the state lists views in the order they were taken,
// a deletion leaving the others' order as it was; the result carries the verdict and the grid.
TEST(CalibrationWizard, ViewsInCaptureOrderWithThumbnailsAndAVerdict) {
    const auto spec = fima::calib::BoardSpec{};
    auto views = fima::testing::syntheticViews(spec, fima::testing::trueCamera(), 6, 11);
    ASSERT_EQ(views.views.size(), 6U);
    CalibrationWizard wizard;
    wizard.start(spec);
    std::vector<int> ids;
    for (const auto& view : views.views)
        ids.push_back(wizard.addView(view.image.clone(), view.name).value());
    ASSERT_TRUE(wizard.deleteView(ids[2]));
    const auto again = wizard.addView(views.views[2].image.clone(), "again");
    ASSERT_TRUE(again.ok());
    auto state = wizard.state();
    std::vector<std::string> sources;
    for (const auto& v : state["views"]) {
        sources.push_back(v["source"]);
        EXPECT_EQ(v["points"].size(), v["corners"].get<std::size_t>());
        EXPECT_LE(v["points"].size(), fima::web::kMaxStateCornersPerView);
    }
    EXPECT_EQ(sources, (std::vector<std::string>{views.views[0].name, views.views[1].name, views.views[3].name,
                                                 views.views[4].name, views.views[5].name, "again"}));

    const auto thumb = wizard.thumbnail(ids[0]);
    ASSERT_TRUE(thumb);
    const cv::Mat image = decodeJpeg(*thumb);
    EXPECT_LE(std::max(image.cols, image.rows), fima::web::kThumbnailMaxSide);
    EXPECT_FALSE(wizard.thumbnail(ids[2])) << "a deleted view's thumbnail";
    EXPECT_FALSE(wizard.thumbnail(9999));

    ASSERT_TRUE(wizard.compute().value());
    state = wizard.state();
    const auto& r = state["result"];
    EXPECT_EQ(r["views_used"], 6);
    EXPECT_EQ(r["coverage"]["corners_per_cell"].size(), r["coverage"]["rows"].get<std::size_t>());
    const std::string text = r["verdict"]["text"];
    const std::string grade = r["verdict"]["grade"];
    EXPECT_NE(grade, "good") << text; // 6 views: fewer than good asks
    EXPECT_EQ(text.rfind(grade + ": RMS 0.", 0), 0U) << text;
    EXPECT_NE(text.find("add views (6 used; 10 or more"), std::string::npos) << text;
}

TEST(CalibrationVerdict, SparseRegionsAreTheNinthsWithUnderHalfTheirCellsReached) {
    EXPECT_TRUE(sparseRegions(grid(16, 9, [](int, int) { return true; })).empty());
    EXPECT_TRUE(sparseRegions(Coverage{}).empty());
    // Only the middle 8 of 16 columns and rows 2-6 of 9 reached: every corner and edge ninth has
    // at most a third of its cells reached (the top edge: one of its three rows); the centre all.
    const auto middle = grid(16, 9, [](int r, int c) { return r >= 2 && r <= 6 && c >= 4 && c <= 11; });
    EXPECT_EQ(sparseRegions(middle),
              (std::vector<std::string>{"the top-left corner", "the top edge", "the top-right corner", "the left edge",
                                        "the right edge", "the bottom-left corner", "the bottom edge",
                                        "the bottom-right corner"}));
    // The last three of 16 columns empty: the right ninths (5 columns each) have 2 of 5 reached.
    const auto left13 = grid(16, 9, [](int, int c) { return c < 13; });
    EXPECT_EQ(sparseRegions(left13),
              (std::vector<std::string>{"the top-right corner", "the right edge", "the bottom-right corner"}));
}

TEST(CalibrationVerdict, GoodUsableOrNotGoodEnoughWithWhatToDo) {
    const auto all = grid(16, 9, [](int, int) { return true; });
    auto v = calibrationVerdict(result(0.07, all, 20));
    EXPECT_EQ(v.grade, VerdictGrade::Good);
    EXPECT_EQ(v.text, "good: RMS 0.07 px, coverage 100%");
    EXPECT_TRUE(v.advice.empty());

    // Good, with the corners of the image unreached: said so, as the example.
    const auto no_corners = grid(16, 9, [](int r, int c) { return !((r < 3 || r > 5) && (c < 3 || c > 12)); });
    ASSERT_GE(no_corners.fraction, 0.6);
    v = calibrationVerdict(result(0.07, no_corners, 20));
    EXPECT_EQ(v.grade, VerdictGrade::Good);
    EXPECT_EQ(v.text, "good: RMS 0.07 px, coverage " + std::to_string(std::lround(100 * no_corners.fraction)) +
                          "%; add views in the corners");
    EXPECT_EQ(v.sparse_regions.size(), 4U);

    // RMS 0.5 px is usable, not good: the view with the highest error is named.
    v = calibrationVerdict(result(0.5, all, 20));
    EXPECT_EQ(v.grade, VerdictGrade::Usable);
    EXPECT_EQ(v.text, "usable: RMS 0.50 px, coverage 100%; delete or retake view 3 (the highest error, 0.75 px) and "
                      "check that the board is flat and its spec is right");

    // An uncertain focal length (views facing the camera) asks for tilted views.
    v = calibrationVerdict(result(0.1, all, 20, 9.0)); // 1% of fx
    EXPECT_EQ(v.grade, VerdictGrade::Usable);
    EXPECT_EQ(v.text, "usable: RMS 0.10 px, coverage 100%; add tilted views (20-45 degrees, in different directions)");
    v = calibrationVerdict(result(0.1, all, 20, 27.0)); // 3%
    EXPECT_EQ(v.grade, VerdictGrade::NotGoodEnough);

    // Each limit of usable alone makes it not good enough.
    const auto third = grid(16, 9, [](int r, int) { return r >= 3 && r <= 5; });
    v = calibrationVerdict(result(0.1, third, 20));
    EXPECT_EQ(v.grade, VerdictGrade::NotGoodEnough);
    EXPECT_EQ(v.text,
              "not good enough: RMS 0.10 px, coverage 33%; add views in the corners, the top edge and the bottom edge");
    EXPECT_EQ(calibrationVerdict(result(1.2, all, 20)).grade, VerdictGrade::NotGoodEnough);
    v = calibrationVerdict(result(0.1, all, 4));
    EXPECT_EQ(v.grade, VerdictGrade::NotGoodEnough);
    EXPECT_EQ(v.text, "not good enough: RMS 0.10 px, coverage 100%; add views (4 used; 10 or more pin down the lens "
                      "distortion)");
    EXPECT_EQ(calibrationVerdict(result(std::nan(""), all, 20)).grade, VerdictGrade::NotGoodEnough);
    // Without standard deviations (a calibration file without them) the rule does without them.
    auto no_sd = result(0.1, all, 20);
    no_sd.std_dev.reset();
    EXPECT_EQ(calibrationVerdict(no_sd).grade, VerdictGrade::Good);
}

namespace {

// The calibrations API over a store in a temporary folder, its routes called through a Router
// with an admin's session given (no socket, no login).
class CalibrationRoutes : public ::testing::Test {
  protected:
    void SetUp() override {
        auto opened = fima::server::Store::open(dir_.file("fima.db"));
        ASSERT_TRUE(opened) << opened.error().message;
        store_ = std::move(*opened);
        auth_ = std::make_unique<fima::web::Authenticator>(*store_);
        fima::web::WebBackend b;
        b.store = store_.get();
        b.stream = "sim";
        ctx_ = std::make_unique<fima::web::ApiContext>(std::move(b), *auth_);
        api_ = std::make_unique<fima::web::CalibrationsApi>(*ctx_);
        router_ = std::make_unique<fima::web::Router>(*auth_);
        api_->addRoutes(*router_);
        fima::web::Principal admin;
        admin.user = "admin";
        admin.role = fima::server::UserRole::Admin;
        admin.csrf_token = "csrf";
        admin_ = admin;
    }

    fima::web::Response call(fima::web::http::verb method, const std::string& target, const std::string& body = "",
                             const std::string& type = "application/json") {
        fima::web::Request req{method, target, 11};
        req.set(fima::web::http::field::host, "127.0.0.1");
        if (method != fima::web::http::verb::get) {
            req.set("X-CSRF-Token", "csrf");
            req.set(fima::web::http::field::content_type, type);
            req.body() = body;
            req.prepare_payload();
        }
        return router_->handle(req, "127.0.0.1", &admin_);
    }

    fima::testing::TempDir dir_;
    std::unique_ptr<fima::server::Store> store_;
    std::unique_ptr<fima::web::Authenticator> auth_;
    std::unique_ptr<fima::web::ApiContext> ctx_;
    std::unique_ptr<fima::web::CalibrationsApi> api_;
    std::unique_ptr<fima::web::Router> router_;
    std::optional<fima::web::Principal> admin_;
};

} // namespace

TEST_F(CalibrationRoutes, ThumbnailsAndStoringWithoutActivating) {
    using fima::web::http::status;
    using fima::web::http::verb;
    const auto spec = fima::calib::BoardSpec{};
    auto views = fima::testing::syntheticViews(spec, fima::testing::trueCamera(), 6, 5);
    ASSERT_EQ(views.views.size(), 6U);
    ASSERT_EQ(
        call(verb::post, "/api/calibration/wizard/start", json{{"board", fima::calib::formatBoardSpec(spec)}}.dump())
            .result(),
        status::ok);
    int first = 0;
    for (const auto& view : views.views) {
        std::vector<unsigned char> png;
        ASSERT_TRUE(cv::imencode(".png", view.image, png));
        const auto up = call(verb::post, "/api/calibration/wizard/upload?name=" + view.name,
                             std::string(png.begin(), png.end()), "image/png");
        ASSERT_EQ(up.result(), status::created) << up.body();
        if (first == 0) first = json::parse(up.body())["added"];
    }

    const auto thumb = call(verb::get, "/api/calibration/wizard/views/" + std::to_string(first) + "/thumbnail");
    ASSERT_EQ(thumb.result(), status::ok) << thumb.body();
    EXPECT_EQ(thumb[fima::web::http::field::content_type], "image/jpeg");
    EXPECT_TRUE(thumb[fima::web::http::field::content_disposition].empty()) << "shown, not downloaded";
    const cv::Mat image = decodeJpeg(thumb.body());
    ASSERT_FALSE(image.empty());
    EXPECT_EQ(image.cols, fima::web::kThumbnailMaxSide); // 1280x720 views
    EXPECT_EQ(image.rows, 135);
    EXPECT_LT(thumb.body().size(), 60'000U);
    for (const char* bad : {"999", "0", "-1", "x", "99999999999"}) {
        const auto r = call(verb::get, std::string("/api/calibration/wizard/views/") + bad + "/thumbnail");
        EXPECT_EQ(r.result(), status::not_found) << bad;
        EXPECT_EQ(json::parse(r.body())["error"], std::string("no view '") + bad + "'");
    }
    EXPECT_EQ(call(verb::get, "/api/calibration/wizard/views/1/thumbnail?camera=2").result(), status::bad_request);

    // Stored without activating: the active calibration stays; then stored and activated.
    ASSERT_TRUE(store_->addCalibration("bench", fima::server::testing::sampleCalibration(), true, 1));
    ASSERT_EQ(call(verb::post, "/api/calibration/wizard/compute", "{}").result(), status::ok);
    auto stored =
        call(verb::post, "/api/calibration/wizard/accept", json{{"name", "spare"}, {"activate", false}}.dump());
    ASSERT_EQ(stored.result(), status::created) << stored.body();
    EXPECT_EQ(json::parse(stored.body())["active"], false);
    auto active = store_->activeCalibration(1);
    ASSERT_TRUE(active && *active);
    EXPECT_EQ((*active)->name, "bench");
    stored = call(verb::post, "/api/calibration/wizard/accept", json{{"name", "new"}, {"activate", true}}.dump());
    ASSERT_EQ(stored.result(), status::created) << stored.body();
    EXPECT_EQ(json::parse(stored.body())["active"], true);
    active = store_->activeCalibration(1);
    ASSERT_TRUE(active && *active);
    EXPECT_EQ((*active)->name, "new");
}
