// Calibration boards and camera calibration: the board spec and its errors; the board's raster
// against OpenCV's own drawing; the lens renderer against OpenCV's projection; calibration on
// synthetic views of a camera with known intrinsics and distortion (fx, fy within 0.5%, cx, cy
// within 2 px); the calibration file's round trip and its refusal of malformed files.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/calib/board.hpp"
#include "core/calib/calibration.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/board_views.hpp"

using namespace fima;
using fima::testing::boardPose;
using fima::testing::syntheticViews;
using fima::testing::trueCamera;
using fima::testing::Views;

namespace {

void expectSpecError(const std::string& spec, const std::string& fragment) {
    const auto r = calib::parseBoardSpec(spec);
    ASSERT_FALSE(r.ok()) << spec;
    EXPECT_NE(r.error().message.find(fragment), std::string::npos) << spec << ": " << r.error().message;
    EXPECT_EQ(r.error().message.rfind("board spec '" + spec + "': ", 0), 0u) << r.error().message;
}

} // namespace

TEST(BoardSpec, ParsesAndFormats) {
    const auto def = calib::parseBoardSpec("charuco").value();
    EXPECT_EQ(def.squares_x, 9);
    EXPECT_EQ(def.squares_y, 6);
    EXPECT_EQ(calib::formatBoardSpec(def), "charuco:9x6,square=25mm,marker=18mm,dict=DICT_5X5_100");
    const auto s = calib::parseBoardSpec(" charuco:7X5, square=3cm ,marker=0.85in,dict=DICT_6X6_250 ").value();
    EXPECT_EQ(s.squares_x, 7);
    EXPECT_EQ(s.squares_y, 5);
    EXPECT_DOUBLE_EQ(s.square_mm, 30);
    EXPECT_DOUBLE_EQ(s.marker_mm, 0.85 * 25.4);
    EXPECT_EQ(s.dictionary, "DICT_6X6_250");
    EXPECT_EQ(s.cornerCount(), 24);
    const std::string canonical = calib::formatBoardSpec(s);
    EXPECT_EQ(calib::formatBoardSpec(calib::parseBoardSpec(canonical).value()), canonical);
    EXPECT_EQ(calib::parseBoardSpec("charuco:square=20,marker=15").value().squares_x, 9); // counts optional
}

TEST(BoardSpec, RefusesBadSpecs) {
    expectSpecError("chessboard:9x6", "must start with 'charuco:'");
    expectSpecError("charuco9x6", "must be followed by ':'");
    expectSpecError("charuco:9by6", "'9by6' is not COLSxROWS");
    expectSpecError("charuco:9x", "is not COLSxROWS");
    expectSpecError("charuco:2x6", "between 3 and 40");
    expectSpecError("charuco:9x41", "between 3 and 40");
    expectSpecError("charuco:9x6,square=25mm,marker=24mm", "must be 0.5 to 0.9 of it");
    expectSpecError("charuco:9x6,marker=5mm", "must be 0.5 to 0.9 of it");
    expectSpecError("charuco:9x6,square=abc", "square: 'abc' is not a length");
    expectSpecError("charuco:9x6,square=-5mm", "must be positive");
    expectSpecError("charuco:9x6,square=300mm,marker=200mm", "over 2000 mm");
    expectSpecError("charuco:9x6,dict=DICT_9X9_1", "unknown dictionary 'DICT_9X9_1'");
    expectSpecError("charuco:20x20,dict=DICT_4X4_50", "needs 200 markers but DICT_4X4_50 has 50");
    expectSpecError("charuco:9x6,square=25mm,square=30mm", "'square' is given twice");
    expectSpecError("charuco:9x6,colour=red", "unknown field 'colour'");
    expectSpecError("charuco:9x6,7x5", "unknown field '7x5'");
    expectSpecError("charuco:9x6,,dict=DICT_5X5_100", "empty field");
}

// The board drawn by FiMa is OpenCV's board: same squares, same markers, same orientation.
TEST(Board, RasterMatchesOpenCvsDrawingAndIsDetected) {
    const calib::BoardSpec spec = calib::parseBoardSpec("charuco:7x5,square=20mm,marker=15mm,dict=DICT_4X4_50").value();
    const auto raster = calib::rasterizeBoard(spec, 10.0, 0.0).value();
    ASSERT_EQ(raster.image.cols, 1400);
    ASSERT_EQ(raster.image.rows, 1000);
    const auto board = calib::makeCharucoBoard(spec).value();
    cv::Mat drawn;
    board->draw(raster.image.size(), drawn, 0, 1);
    cv::Mat diff;
    cv::absdiff(raster.image, drawn, diff);
    EXPECT_LT(cv::countNonZero(diff > 128), raster.image.total() / 200) << "more than edge pixels differ";

    const auto with_margin = calib::rasterizeBoard(spec, 10.0, 10.0).value();
    const auto found = calib::detectBoard(with_margin.image, board);
    EXPECT_EQ(found.markers, spec.markerCount());
    ASSERT_EQ(static_cast<int>(found.corners.size()), spec.cornerCount());
    double worst = 0;
    for (std::size_t k = 0; k < found.ids.size(); ++k) {
        const cv::Point3f& c = board->chessboardCorners[static_cast<std::size_t>(found.ids[k])];
        const cv::Point2d expected((c.x + 10) * 10 - 0.5, (c.y + 10) * 10 - 0.5);
        worst = std::max(worst, cv::norm(cv::Point2d(found.corners[k]) - expected));
    }
    EXPECT_LT(worst, 0.05);
}

TEST(Board, RefusesBadRasters) {
    const calib::BoardSpec spec;
    EXPECT_FALSE(calib::rasterizeBoard(spec, 0, 0).ok());
    EXPECT_FALSE(calib::rasterizeBoard(spec, 1.0, -1).ok());
    EXPECT_NE(calib::rasterizeBoard(spec, 0.5, 0).error().message.find("raise the resolution"), std::string::npos);
    EXPECT_NE(calib::rasterizeBoard(spec, 100, 0).error().message.find("too large"), std::string::npos);
    const auto pdf = calib::renderBoardPdf(spec).value();
    EXPECT_EQ(std::string(pdf.begin(), pdf.begin() + 5), "%PDF-");
    EXPECT_EQ(calib::renderBoardSvg(spec).value().rfind("<?xml", 0), 0u);
}

// The lens renderer agrees with OpenCV's projection: board corners found in a distorted view lie
// where cv::projectPoints puts them.
TEST(PlanarRenderer, DistortedViewMatchesOpenCvProjection) {
    const calib::BoardSpec spec;
    const sim::CameraModel cam = trueCamera();
    const auto board = calib::makeCharucoBoard(spec).value();
    const auto raster = calib::rasterizeBoard(spec, 6.0, 8.0).value();
    const sim::PlanarTexture texture{raster.image, raster.px_per_mm, {-8, -8}};
    // Off-centre and tilted, so that the distortion bends the board's lines by several px.
    const sim::Pose pose = boardPose(spec, cam, 760, 420, 380, 25, -20, 10);
    sim::ImagingOptions o;
    o.supersample = 2;
    o.blur_sigma_px = 0.7;
    const cv::Mat image = sim::renderPlanar(texture, cam, pose, o).value();
    const auto found = calib::detectBoard(image, board);
    ASSERT_GE(static_cast<int>(found.corners.size()), 30);
    cv::Vec3d rvec;
    cv::Rodrigues(pose.rotation, rvec);
    std::vector<cv::Point3f> object;
    for (int id : found.ids)
        object.push_back(board->chessboardCorners[static_cast<std::size_t>(id)]);
    std::vector<cv::Point2f> projected;
    cv::projectPoints(object, rvec, pose.translation, cam.matrix(), cam.distortion(), projected);
    double worst = 0, bend = 0, sum2 = 0;
    for (std::size_t k = 0; k < projected.size(); ++k) {
        worst = std::max(worst, cv::norm(found.corners[k] - projected[k]));
        sum2 += std::pow(cv::norm(found.corners[k] - projected[k]), 2);
        const cv::Point2d mine = sim::projectPoint(cam, pose, {object[k].x, object[k].y});
        EXPECT_LT(cv::norm(mine - cv::Point2d(projected[k])), 1e-3);
        sim::CameraModel pinhole = cam;
        pinhole.k1 = pinhole.k2 = pinhole.p1 = pinhole.p2 = 0;
        bend = std::max(bend, cv::norm(mine - sim::projectPoint(pinhole, pose, {object[k].x, object[k].y})));
    }
    EXPECT_GT(bend, 5.0) << "the lens should move corners by several px";
    const double rms = std::sqrt(sum2 / static_cast<double>(projected.size()));
    std::printf("distorted view: corners %.3f px RMS, %.3f px worst from cv::projectPoints; lens bend %.1f px\n", rms,
                worst, bend);
    EXPECT_LT(rms, 0.08) << "detected corners off the projection"; // 0.046 px without the lens
    EXPECT_LT(worst, 0.2) << "detected corners off the projection";

    sim::CameraModel folded = cam;
    folded.k1 = -1.5;
    EXPECT_NE(sim::renderPlanar(texture, folded, pose).error().message.find("folds over"), std::string::npos);
    sim::PlanarTexture empty;
    EXPECT_FALSE(sim::renderPlanar(empty, cam, pose).ok());
}

// The issue's definition of done: fx, fy within 0.5% and the principal point within 2 px.
TEST(Calibration, RecoversKnownIntrinsicsFromSyntheticViews) {
    const calib::BoardSpec spec;
    const sim::CameraModel cam = trueCamera();
    Views v = syntheticViews(spec, cam, 20, 7);
    ASSERT_EQ(v.views.size(), 20u);
    v.views.push_back({"blank.png", cv::Mat(cam.height, cam.width, CV_8UC1, cv::Scalar(128))});
    const auto c = calib::calibrate(v.views, spec);
    ASSERT_TRUE(c.ok()) << c.error().message;
    ASSERT_TRUE(c->std_dev.has_value());
    const double efx = std::abs(c->fx() / cam.fx - 1), efy = std::abs(c->fy() / cam.fy - 1);
    const double ecx = std::abs(c->cx() - cam.cx), ecy = std::abs(c->cy() - cam.cy);
    std::printf("calibration: rms %.3f px, fx %.2f (%.3f%%), fy %.2f (%.3f%%), cx %.2f (%.2f px), cy %.2f (%.2f px), "
                "k1 %.4f k2 %.4f p1 %.5f p2 %.5f k3 %.4f, coverage %.0f%%\n",
                c->rms_px, c->fx(), 100 * efx, c->fy(), 100 * efy, c->cx(), ecx, c->cy(), ecy, c->distortion[0],
                c->distortion[1], c->distortion[2], c->distortion[3], c->distortion[4], 100 * c->coverage.fraction);
    std::printf("std dev: fx %.3f fy %.3f cx %.3f cy %.3f\n", c->std_dev->fx, c->std_dev->fy, c->std_dev->cx,
                c->std_dev->cy);
    EXPECT_LT(efx, 0.005);
    EXPECT_LT(efy, 0.005);
    EXPECT_LT(ecx, 2.0);
    EXPECT_LT(ecy, 2.0);
    EXPECT_LT(c->rms_px, 0.3);
    EXPECT_NEAR(c->distortion[0], cam.k1, 0.03);
    ASSERT_EQ(c->distortion.size(), 5u);
    EXPECT_GT(c->std_dev->fx, 0);
    EXPECT_LT(c->std_dev->fx, 0.005 * cam.fx);
    EXPECT_EQ(c->image_size, cv::Size(cam.width, cam.height));
    ASSERT_EQ(c->views.size(), 21u);
    for (std::size_t i = 0; i < 20; ++i) {
        EXPECT_TRUE(c->views[i].used) << c->views[i].name << ": " << c->views[i].problem;
        EXPECT_GT(c->views[i].rms_px, 0);
        EXPECT_LT(c->views[i].rms_px, 0.5);
    }
    EXPECT_FALSE(c->views[20].used);
    EXPECT_EQ(c->views[20].problem, "no board marker found");
    EXPECT_GT(c->coverage.fraction, 0.5);
    EXPECT_LT(c->coverage.fraction, 1.0);
    EXPECT_EQ(c->coverage.map().size(), static_cast<std::size_t>(c->coverage.rows));

    // The corners themselves, against the truth.
    const auto board = calib::makeCharucoBoard(spec).value();
    double sum2 = 0;
    int n = 0;
    for (std::size_t i = 0; i < 5; ++i) {
        const auto found = calib::detectBoard(v.views[i].image, board);
        for (std::size_t k = 0; k < found.ids.size(); ++k) {
            const cv::Point3f& p = board->chessboardCorners[static_cast<std::size_t>(found.ids[k])];
            sum2 +=
                std::pow(cv::norm(cv::Point2d(found.corners[k]) - sim::projectPoint(cam, v.poses[i], {p.x, p.y})), 2);
            ++n;
        }
    }
    std::printf("corner error against the truth: rms %.3f px over %d corners\n", std::sqrt(sum2 / n), n);
    EXPECT_LT(std::sqrt(sum2 / n), 0.2);

    // The file holds what was measured.
    const auto back = calib::parseCalibration(calib::calibrationJson(*c).dump(2)).value();
    EXPECT_EQ(back.image_size, c->image_size);
    EXPECT_EQ(back.distortion, c->distortion);
    EXPECT_EQ(back.board, calib::formatBoardSpec(spec));
    for (int r = 0; r < 3; ++r) {
        for (int k = 0; k < 3; ++k)
            EXPECT_EQ(back.camera_matrix(r, k), c->camera_matrix(r, k));
    }
    EXPECT_EQ(back.views.size(), 21u);
    EXPECT_EQ(back.views[20].problem, "no board marker found");
    EXPECT_EQ(back.coverage.corners_per_cell, c->coverage.corners_per_cell);
    EXPECT_EQ(back.std_dev->distortion, c->std_dev->distortion);
}

TEST(Calibration, RefusesViewsThatCannotCalibrate) {
    const calib::BoardSpec spec;
    const sim::CameraModel cam = trueCamera();
    Views v = syntheticViews(spec, cam, 3, 11);
    auto r = calib::calibrate(v.views, spec);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.error().message.find("only 3 of 3 views show enough of the board (need 5)"), std::string::npos)
        << r.error().message;

    // A board mostly out of view: too few corners, named in the error.
    const auto raster = calib::rasterizeBoard(spec, 6.0, 8.0).value();
    const sim::PlanarTexture texture{raster.image, raster.px_per_mm, {-8, -8}};
    sim::ImagingOptions o;
    o.supersample = 2;
    auto edge = sim::renderPlanar(texture, cam, boardPose(spec, cam, -150, 360, 450, 0, 0, 0), o).value();
    v.views.push_back({"edge.png", edge});
    r = calib::calibrate(v.views, spec);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.error().message.find("edge.png: "), std::string::npos) << r.error().message;
    EXPECT_NE(r.error().message.find("corners (need 8)"), std::string::npos) << r.error().message;

    const calib::BoardSpec other = calib::parseBoardSpec("charuco:9x6,dict=DICT_6X6_250").value();
    r = calib::calibrate(v.views, other);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.error().message.find("no ChArUco board found in any of the 4 views"), std::string::npos)
        << r.error().message;

    std::vector<calib::CalibrationView> mixed = v.views;
    mixed.push_back({"small.png", cv::Mat(480, 640, CV_8UC1, cv::Scalar(0))});
    r = calib::calibrate(mixed, spec);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.error().message.find("small.png is 640x480 but view0.png is 1280x720"), std::string::npos)
        << r.error().message;

    EXPECT_FALSE(calib::calibrate({}, spec).ok());
    EXPECT_NE(calib::calibrate({{"e.png", cv::Mat()}}, spec).error().message.find("e.png: empty image"),
              std::string::npos);
    calib::CalibrationOptions bad;
    bad.min_corners = 3;
    EXPECT_FALSE(calib::calibrate(v.views, spec, bad).ok());
}

namespace {

// A valid file, edited by `edit`, must be refused with `fragment` in the message.
void expectFileError(const std::function<void(nlohmann::json&)>& edit, const std::string& fragment) {
    nlohmann::json j = {{"format", "fima-calibration/1"},
                        {"image_size", {{"width", 1280}, {"height", 720}}},
                        {"camera_matrix", {{900.0, 0.0, 640.0}, {0.0, 900.0, 360.0}, {0.0, 0.0, 1.0}}},
                        {"distortion", {-0.1, 0.05, 0.0, 0.0, 0.0}},
                        {"rms_px", 0.2}};
    ASSERT_TRUE(calib::calibrationFromJson(j).ok()) << calib::calibrationFromJson(j).error().message;
    edit(j);
    const auto r = calib::calibrationFromJson(j);
    ASSERT_FALSE(r.ok()) << j.dump();
    EXPECT_NE(r.error().message.find(fragment), std::string::npos) << r.error().message;
    EXPECT_EQ(r.error().message.rfind("calibration: ", 0), 0u);
}

} // namespace

TEST(CalibrationFile, RefusesMalformedFiles) {
    using J = nlohmann::json;
    EXPECT_NE(calib::parseCalibration("{not json").error().message.find("not valid JSON"), std::string::npos);
    EXPECT_NE(calib::parseCalibration("[1, 2]").error().message.find("not a JSON object"), std::string::npos);
    EXPECT_FALSE(calib::parseCalibration(R"({"format": "fima-calibration/1", "rms_px": NaN})").ok());
    expectFileError([](J& j) { j.erase("format"); }, "missing field 'format'");
    expectFileError([](J& j) { j["format"] = "fima-calibration/2"; }, "version 'fima-calibration/2' is not supported");
    expectFileError([](J& j) { j["format"] = "opencv-yaml"; }, "is not a FiMa calibration");
    expectFileError([](J& j) { j["format"] = 1; }, "'format' must be a string");
    expectFileError([](J& j) { j.erase("image_size"); }, "missing field 'image_size'");
    expectFileError([](J& j) { j["image_size"].erase("height"); }, "missing field 'image_size.height'");
    expectFileError([](J& j) { j["image_size"]["width"] = -1280; }, "'image_size.width' must be from 1 to 65535");
    expectFileError([](J& j) { j["image_size"]["width"] = 12.5; }, "'image_size.width' must be an integer");
    expectFileError([](J& j) { j["camera_matrix"] = J::array({1, 2, 3}); }, "'camera_matrix[0]' must be an array");
    expectFileError([](J& j) { j["camera_matrix"].erase(2); }, "must be 3 rows of 3 numbers");
    expectFileError([](J& j) { j["camera_matrix"][1] = {0.0, 900.0}; }, "'camera_matrix[1]' must hold 3 numbers");
    expectFileError([](J& j) { j["camera_matrix"][0][0] = -900.0; }, "focal lengths fx and fy must be positive");
    expectFileError([](J& j) { j["camera_matrix"][1][1] = "900"; }, "'camera_matrix[1][1]' must be a number");
    expectFileError([](J& j) { j["camera_matrix"][0][1] = 0.5; }, "(skew) must be 0");
    expectFileError([](J& j) { j["camera_matrix"][2][2] = 2.0; }, "must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]");
    expectFileError([](J& j) { j["camera_matrix"][0][2] = 1500.0; }, "principal point (cx, cy) must lie inside");
    expectFileError([](J& j) { j["distortion"] = {0.1, 0.2, 0.3}; }, "4, 5, 8, 12 or 14 coefficients (got 3)");
    expectFileError([](J& j) { j["distortion"][0] = nullptr; }, "'distortion[0]' must be a number");
    expectFileError([](J& j) { j["distortion_model"] = "fisheye"; }, "'distortion_model' must be \"opencv\"");
    expectFileError([](J& j) { j["rms_px"] = -0.1; }, "'rms_px' must not be negative");
    expectFileError([](J& j) { j.erase("rms_px"); }, "missing field 'rms_px'");
    expectFileError([](J& j) { j["board"] = "charuco:2x2"; }, "between 3 and 40");
    expectFileError(
        [](J& j) {
            j["std_dev"] = {{"fx", 1.0}, {"fy", 1.0}, {"cx", 1.0}, {"cy", 1.0}, {"distortion", {0.1}}};
        },
        "as many values as 'distortion'");
    expectFileError([](J& j) { j["std_dev"] = {{"fx", 1.0}}; }, "missing field 'std_dev.fy'");
    expectFileError(
        [](J& j) {
            j["coverage"] = {{"fraction", 0.5}, {"columns", 2}, {"rows", 1}, {"corners_per_cell", {{1}}}};
        },
        "must hold 'coverage.columns' counts");
    expectFileError(
        [](J& j) {
            j["coverage"] = {{"fraction", 1.5}, {"columns", 1}, {"rows", 1}, {"corners_per_cell", {{1}}}};
        },
        "'coverage.fraction' must be from 0 to 1");
    expectFileError(
        [](J& j) {
            j["views"] = {{{"markers", 1}, {"corners", 4}, {"used", true}, {"rms_px", 0.1}}};
        },
        "missing field 'views[0].name'");
    expectFileError(
        [](J& j) {
            j["views"] = {{{"name", "a"}, {"markers", 1}, {"corners", 4}, {"used", true}}};
        },
        "missing field 'views[0].rms_px'");
    // A number too large for a double is not finite.
    const auto huge = calib::parseCalibration(R"({"format": "fima-calibration/1",
        "image_size": {"width": 1280, "height": 720},
        "camera_matrix": [[1e999, 0, 640], [0, 900, 360], [0, 0, 1]], "distortion": [0, 0, 0, 0], "rms_px": 0})");
    EXPECT_FALSE(huge.ok());
}
