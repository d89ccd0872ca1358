// Black-box tests of the fima program: its help, its files, and its refusal of bad input
// (exit code 2, one clear line on stderr, nothing written).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/aruco.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/cli_runner.hpp"
#include "tests/support/id_collisions.hpp"
#include "tests/support/peers.hpp"

namespace fs = std::filesystem;

using fima::test::Cli;
using fima::test::CliRun;
using fima::test::quote;
using fima::test::slurp;

TEST_F(Cli, HelpAndVersion) {
    CliRun r = fima({"--help"});
    EXPECT_EQ(r.exit_code, 0);
    for (const char* cmd : {"generate", "demo", "capacity"})
        EXPECT_NE(r.out.find(cmd), std::string::npos) << cmd;
    r = fima({"generate", "--help"});
    EXPECT_EQ(r.exit_code, 0);
    for (const char* opt : {"--text", "--size", "--out", "--dpi", "--kind", "--layout", "--csv", "--out-dir",
                            "--id-count", "--min-module", "Exit codes"}) {
        EXPECT_NE(r.out.find(opt), std::string::npos) << opt;
    }
    r = fima({"--version"});
    EXPECT_EQ(r.exit_code, 0);
    EXPECT_EQ(r.out.rfind("fima 0.", 0), 0u) << r.out;
    r = fima({});
    EXPECT_EQ(r.exit_code, 2);
}

// The issue's definition of done: `fima generate --text DAH-pattern --size 50mm --out dah.png`
// makes a marker that ZXing, OpenCV and libapriltag read as 'DAH-pattern', ids 134 and 479.
TEST_F(Cli, GeneratedPngIsReadByZxingOpenCvAndApriltag) {
    const CliRun r = fima({"generate", "--text", "DAH-pattern", "--size", "50mm", "--out", path("dah.png"), "--layout",
                           path("dah.json")});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const cv::Mat gray = cv::imread(path("dah.png"), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(gray.empty());
    const auto layout = nlohmann::json::parse(slurp(path("dah.json")));
    EXPECT_EQ(layout["ids"]["top_right"], 134);
    EXPECT_EQ(layout["ids"]["bottom_left"], 479);
    EXPECT_EQ(layout["image"]["width"], gray.cols);
    for (const auto& [name, text] :
         {std::pair{"dm_top_left", "%DAH-pattern"}, std::pair{"dm_bottom_right", "&DAH-pattern"}}) {
        const auto& q = layout["corners_px"][name];
        const double m = layout["data_matrix"]["module_mm"].get<double>() * layout["image"]["px_per_mm"].get<double>();
        const cv::Rect crop(cv::Point(int(q[0][0].get<double>() - m), int(q[0][1].get<double>() - m)),
                            cv::Point(int(q[2][0].get<double>() + m), int(q[2][1].get<double>() + m)));
        EXPECT_EQ(fima::test::zxingDecode(gray(crop).clone(), false), text);
    }
    for (const auto& tags : {fima::test::opencvStockTag36h10(gray), fima::test::apriltagTag36h10(gray)}) {
        std::vector<int> ids;
        ids.reserve(tags.size());
        for (const auto& t : tags)
            ids.push_back(t.id);
        std::sort(ids.begin(), ids.end());
        EXPECT_EQ(ids, (std::vector<int>{134, 479}));
    }
}

TEST_F(Cli, WritesEachFormat) {
    for (const char* name : {"m.svg", "m.pdf", "M.PNG"}) {
        const CliRun r = fima({"generate", "--text", "ST-042", "--out", path(name), "--dpi", "300"});
        EXPECT_EQ(r.exit_code, 0) << r.err;
        EXPECT_NE(r.out.find("ids"), std::string::npos);
    }
    EXPECT_EQ(slurp(path("m.svg")).rfind("<?xml", 0), 0u);
    EXPECT_EQ(slurp(path("m.pdf")).rfind("%PDF-", 0), 0u);
    EXPECT_EQ(slurp(path("M.PNG")).substr(1, 3), "PNG");
    for (const char* kind : {"aruco", "dm", "dmbox"}) {
        const CliRun r =
            fima({"generate", "--kind", kind, "--text", "ST-042", "--out", path(std::string(kind) + ".svg")});
        EXPECT_EQ(r.exit_code, 0) << kind << r.err;
    }
    EXPECT_EQ(fima({"generate", "--kind", "aruco", "--id", "7", "--out", path("id7.svg")}).exit_code, 0);
}

TEST_F(Cli, CapacityAndDemo) {
    CliRun r = fima({"capacity", "--size", "50mm"});
    EXPECT_EQ(r.exit_code, 0);
    EXPECT_NE(r.out.find("up to 17 ASCII characters or 15 UTF-8 bytes"), std::string::npos) << r.out;
    r = fima({"demo", "--out-dir", path("demo")});
    EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
    EXPECT_NE(r.out.find("all sub-markers read back as generated"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("detector on a simulated IR frame"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("'DAH-pattern', ids 134/479"), std::string::npos) << r.out;
    EXPECT_TRUE(fs::exists(path("demo/ir-frame.png")));
    EXPECT_TRUE(fs::exists(path("demo/dah.pdf")));
}

TEST_F(Cli, RefusesBadInput) {
    expectRefused({"generate", "--text", "", "--out", path("x.png")}, "payload is empty");
    expectRefused({"generate", "--text", "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefgh", "--out", path("x.png")},
                  "holds up to 17 ASCII characters");
    expectRefused({"generate", "--text", "x", "-K", "1", "--out", path("x.png")}, "between 2 and 2320");
    expectRefused({"generate", "--text", "x", "--id-count", "2321", "--out", path("x.png")}, "between 2 and 2320");
    expectRefused({"generate", "--text", "x", "--size", "20mm", "--out", path("x.png")},
                  "use a size of 30.6 mm or more");
    expectRefused({"generate", "--text", "x", "--size", "fifty", "--out", path("x.png")}, "is not a length");
    expectRefused({"generate", "--text", "x", "--size", "-5mm", "--out", path("x.png")}, "must be positive");
    expectRefused({"generate", "--text", "x", "--out", path("x.jpg")}, "unknown output format '.jpg'");
    expectRefused({"generate", "--text", "x", "--out", path("x")}, "unknown output format");
    expectRefused({"generate", "--text", "x", "--out", path("no/such/folder/x.png")}, "cannot write");
    expectRefused({"generate", "--text", "x", "--dpi", "10", "--out", path("x.png")}, "dpi must be between");
    expectRefused({"generate", "--text", "abcdefghijklmnop", "--dpi", "50", "--out", path("x.png")}, "raise the dpi");
    expectRefused({"generate", "--text", "\xFF", "--out", path("x.png")}, "not valid UTF-8");
    expectRefused({"generate", "--text", "x", "--kind", "qr", "--out", path("x.png")}, "unknown marker kind 'qr'");
    expectRefused({"generate", "--text", "x", "--id", "3", "--out", path("x.png")}, "--id is for --kind aruco");
    expectRefused({"generate", "--kind", "aruco", "--id", "2320", "--out", path("x.png")}, "between 0 and 2319");
    expectRefused({"generate", "--text", "x"}, "--out");
    expectRefused({"generate", "--out", path("x.png")}, "--text");
    expectRefused({"generate", "--text", "x", "--out", path("x.png"), "--layout", path("no/such/x.json")},
                  "cannot write");
    expectRefused({"generate", "--text", "x", "--bogus", "--out", path("x.png")}, "--bogus");
}

TEST_F(Cli, FailureKeepsAnExistingFileWhole) {
    ASSERT_EQ(fima({"generate", "--text", "first", "--out", path("keep.svg")}).exit_code, 0);
    const std::string before = slurp(path("keep.svg"));
    expectRefused({"generate", "--text", std::string(40, 'x'), "--out", path("keep.svg")}, "ASCII characters");
    EXPECT_EQ(slurp(path("keep.svg")), before);
}

TEST_F(Cli, CsvWritesAPlantsMarkers) {
    std::ofstream(path("stations.csv")) << "payload,file\nST-001,dock-a\nST-002,\n\"Halle 3, Tor 2\",gate\n";
    const CliRun r = fima({"generate", "--csv", path("stations.csv"), "--out-dir", path("out"), "--format", "svg"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    for (const char* f : {"out/dock-a.svg", "out/dock-a.layout.json", "out/ST-002.svg", "out/gate.svg"}) {
        EXPECT_TRUE(fs::exists(path(f))) << f;
    }
    const auto layout = nlohmann::json::parse(slurp(path("out/gate.layout.json")));
    EXPECT_EQ(layout["payload"], "Halle 3, Tor 2");
}

TEST_F(Cli, CsvIsAllOrNothing) {
    std::ofstream(path("bad.csv")) << "ST-001\nST-002\n\"\"\nST-004\n";
    expectRefused({"generate", "--csv", path("bad.csv"), "--out-dir", path("out")}, "bad.csv:3: payload is empty");
    EXPECT_FALSE(fs::exists(path("out")));
    std::ofstream(path("dup.csv")) << "ST-001\nST-001\n";
    expectRefused({"generate", "--csv", path("dup.csv"), "--out-dir", path("out")},
                  "dup.csv:2: payload 'ST-001' repeats");
    std::ofstream(path("long.csv")) << "ok\n" << std::string(40, 'y') << "\n";
    expectRefused({"generate", "--csv", path("long.csv"), "--out-dir", path("out")}, "long.csv:2:");
    expectRefused({"generate", "--csv", path("missing.csv"), "--out-dir", path("out")}, "cannot read");
    expectRefused({"generate", "--csv", path("dup.csv"), "--out-dir", path("out"), "--format", "gif"},
                  "unknown format 'gif'");
    std::ofstream(path("quote.csv")) << "\"open\n";
    expectRefused({"generate", "--csv", path("quote.csv"), "--out-dir", path("out")}, "unterminated");
}

// The PDF prints at exact size: rasterised by poppler at 300 dpi, the ArUco cells are where the
// geometry puts them, to within a pixel (0.085 mm), and decode to the right ids.
TEST_F(Cli, PdfPrintsAtExactSize) {
    ASSERT_EQ(fima({"generate", "--text", "DAH-pattern", "--size", "50mm", "--out", path("dah.pdf")}).exit_code, 0);
    const std::string cmd =
        "pdftoppm -r 300 -gray -png -singlefile " + quote(path("dah.pdf")) + " " + quote(path("page"));
    ASSERT_EQ(std::system(cmd.c_str()), 0) // NOLINT(concurrency-mt-unsafe)
        << "pdftoppm (poppler-utils) is needed: packaging/install-deps.sh";
    const cv::Mat page = cv::imread(path("page.png"), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(page.empty());
    EXPECT_NEAR(page.cols, 210 / 25.4 * 300, 2); // A4
    const auto tags = fima::test::opencvStockTag36h10(page);
    ASSERT_EQ(tags.size(), 2u);
    const double px_per_mm = 300 / 25.4, cell_mm = 8 * 50.0 / 17, centres_mm = 9 * 50.0 / 17 * std::sqrt(2.0);
    for (const auto& t : tags) {
        EXPECT_TRUE(t.id == 134 || t.id == 479) << t.id;
        EXPECT_NEAR(cv::norm(t.corners[0] - t.corners[1]) / px_per_mm, cell_mm, 0.1);
        EXPECT_NEAR(cv::norm(t.corners[1] - t.corners[2]) / px_per_mm, cell_mm, 0.1);
    }
    const cv::Point2d c0 = (tags[0].corners[0] + tags[0].corners[2]) * 0.5;
    const cv::Point2d c1 = (tags[1].corners[0] + tags[1].corners[2]) * 0.5;
    EXPECT_NEAR(cv::norm(c0 - c1) / px_per_mm, centres_mm, 0.1);
}

TEST_F(Cli, DetectReadsGeneratedMarkersAndReportsBadFiles) {
    ASSERT_EQ(fima({"generate", "--text", "DAH-pattern", "--out", path("dah.png"), "--dpi", "300"}).exit_code, 0);
    std::ofstream(path("corrupt.png")) << "\x89PNG\r\n\x1a\nthis is not a PNG";
    const CliRun r =
        fima({"detect", "--json", path("dah.png"), path("corrupt.png"), path("missing.png"), path("dah.png")});
    EXPECT_EQ(r.exit_code, 1) << "an unreadable image makes the exit code 1";
    std::istringstream lines(r.out);
    std::vector<nlohmann::json> objects;
    for (std::string line; std::getline(lines, line);)
        objects.push_back(nlohmann::json::parse(line));
    ASSERT_EQ(objects.size(), 4u) << r.out;
    for (std::size_t i : {std::size_t{0}, std::size_t{3}}) {
        const auto& o = objects[i];
        EXPECT_EQ(o["file"], path("dah.png"));
        EXPECT_GT(o["width"].get<int>(), 0);
        ASSERT_EQ(o["detections"].size(), 1u);
        const auto& d = o["detections"][0];
        EXPECT_EQ(d["type"], "dah");
        EXPECT_EQ(d["payload"], "DAH-pattern");
        EXPECT_EQ(d["ids"]["top_right"], 134);
        EXPECT_EQ(d["ids"]["bottom_left"], 479);
        EXPECT_EQ(d["found"].size(), 4u);
    }
    EXPECT_NE(objects[1]["error"].get<std::string>().find("cannot decode"), std::string::npos);
    EXPECT_NE(objects[2]["error"].get<std::string>().find("no such file"), std::string::npos);

    const CliRun aruco = fima({"detect", "--kind", "aruco", path("dah.png")});
    EXPECT_EQ(aruco.exit_code, 0);
    EXPECT_NE(aruco.out.find("ArUco 134"), std::string::npos) << aruco.out;
    EXPECT_NE(aruco.out.find("ArUco 479"), std::string::npos) << aruco.out;
    const CliRun debug = fima({"detect", "--debug-dir", path("dbg"), path("dah.png")});
    EXPECT_EQ(debug.exit_code, 0);
    EXPECT_TRUE(fs::exists(path("dbg/dah.2-candidates.png")));
}

TEST_F(Cli, DetectRefusesBadOptions) {
    expectRefused({"detect", "--kind", "qr", "x.png"}, "unknown kind 'qr'");
    expectRefused({"detect", "--dict", "DICT_9X9", "x.png"}, "unknown dictionary 'DICT_9X9'");
    expectRefused({"detect", "-K", "1", "x.png"}, "between 2 and 2320");
    expectRefused({"detect"}, "images");
}

// --- calibration boards and fima calibrate (docs/calibration.md) ---

namespace {

constexpr const char* kDefaultBoard = "charuco:9x6,square=25mm,marker=18mm,dict=DICT_5X5_100";

// Photographs a printed board (a PNG written by `fima generate --charuco` at `dpi`, 10 mm margin)
// with a pinhole camera (fx = fy = 800, centre (640, 360)) from `n` poses: a perspective warp of the
// print, slightly blurred, over a grey wall.
std::vector<std::string> photographBoard(const std::string& board_png, double dpi, int n, const fs::path& dir) {
    const cv::Mat print = cv::imread(board_png, cv::IMREAD_GRAYSCALE);
    const double s = dpi / 25.4, w = 225, h = 150;
    const cv::Matx33d k(800, 0, 640, 0, 800, 360, 0, 0, 1);
    const cv::Matx33d png_to_board(1 / s, 0, 0.5 / s - 10, 0, 1 / s, 0.5 / s - 10, 0, 0, 1);
    std::vector<std::string> files;
    for (int i = 0; i < n; ++i) {
        const double yaw = (i % 3 - 1) * 30.0, pitch = ((i / 3) % 3 - 1) * 25.0, z = 480 + 20.0 * (i % 4);
        cv::Matx33d r;
        cv::Rodrigues(cv::Vec3d(pitch, yaw, 5.0 * (i % 2)) * (CV_PI / 180), r);
        const cv::Vec3d centre((i % 3 - 1) * 80.0, ((i / 3) % 3 - 1) * 50.0, z);
        const cv::Vec3d t = centre - r * cv::Vec3d(w / 2, h / 2, 0);
        const cv::Matx33d plane(r(0, 0), r(0, 1), t[0], r(1, 0), r(1, 1), t[1], r(2, 0), r(2, 1), t[2]);
        cv::Mat view;
        cv::warpPerspective(print, view, cv::Mat(k * plane * png_to_board), {1280, 720}, cv::INTER_LINEAR,
                            cv::BORDER_CONSTANT, cv::Scalar(110));
        cv::GaussianBlur(view, view, {0, 0}, 0.7);
        files.push_back((dir / ("view" + std::to_string(i) + ".png")).string());
        cv::imwrite(files.back(), view);
    }
    return files;
}

} // namespace

// The board prints at exact size: poppler's raster of the PDF at 150 dpi holds all 27 markers
// with 18 mm sides.
TEST_F(Cli, GeneratesChArUcoBoards) {
    CliRun r = fima({"generate", "--charuco", "--out", path("board.pdf")});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find(kDefaultBoard), std::string::npos) << r.out;
    const std::string cmd =
        "pdftoppm -r 150 -gray -png -singlefile " + quote(path("board.pdf")) + " " + quote(path("page"));
    ASSERT_EQ(std::system(cmd.c_str()), 0); // NOLINT(concurrency-mt-unsafe)
    const cv::Mat page = cv::imread(path("page.png"), cv::IMREAD_GRAYSCALE);
    EXPECT_NEAR(page.cols, 297 / 25.4 * 150, 2); // A4 landscape
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<int> ids;
    cv::aruco::detectMarkers(page, cv::aruco::getPredefinedDictionary(cv::aruco::DICT_5X5_100), corners, ids);
    EXPECT_EQ(ids.size(), 27u);
    for (const auto& c : corners)
        EXPECT_NEAR(cv::norm(c[0] - c[1]) / (150 / 25.4), 18.0, 0.25);
    for (const char* name : {"b.png", "b.svg"}) {
        r = fima({"generate", "--charuco", "--board", "charuco:5x4,square=20mm,marker=15mm", "--dpi", "100", "--out",
                  path(name)});
        EXPECT_EQ(r.exit_code, 0) << r.err;
    }
    EXPECT_EQ(slurp(path("b.svg")).rfind("<?xml", 0), 0u);
    EXPECT_EQ(cv::imread(path("b.png"), cv::IMREAD_GRAYSCALE).cols, static_cast<int>(std::lround(120 / 25.4 * 100)));
    expectRefused({"generate", "--charuco", "--board", "charuco:2x2", "--out", path("x.pdf")}, "between 3 and 40");
    expectRefused({"generate", "--charuco", "--board", "grid:9x6", "--out", path("x.pdf")}, "must start with");
    expectRefused({"generate", "--charuco", "--out", path("x.gif")}, "unknown output format '.gif'");
    expectRefused({"generate", "--charuco", "--text", "x", "--out", path("x.pdf")}, "excludes");
    expectRefused({"generate", "--board", kDefaultBoard, "--text", "x", "--out", path("x.pdf")}, "--charuco");
    expectRefused({"generate", "--charuco"}, "--out");
}

TEST_F(Cli, CalibrateReportsAndWritesTheFile) {
    ASSERT_EQ(fima({"generate", "--charuco", "--dpi", "60", "--out", path("board.png")}).exit_code, 0);
    fs::create_directories(dir_ / "views");
    const auto views = photographBoard(path("board.png"), 60, 12, dir_ / "views");
    std::vector<std::string> args{"calibrate", "--board", kDefaultBoard, "-o", path("calib.json")};
    args.insert(args.end(), views.begin(), views.end());
    CliRun r = fima(args);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    for (const char* part : {"calibration from 12 of 12 views", "RMS reprojection error", "fx ", "cy ", "distortion k1",
                             "view11.png", "coverage: corners reach", "wrote "}) {
        EXPECT_NE(r.out.find(part), std::string::npos) << part << "\n" << r.out;
    }
    const auto j = nlohmann::json::parse(slurp(path("calib.json")));
    EXPECT_EQ(j["format"], "fima-calibration/1");
    EXPECT_EQ(j["image_size"]["width"], 1280);
    EXPECT_NEAR(j["camera_matrix"][0][0].get<double>(), 800, 16);
    EXPECT_NEAR(j["camera_matrix"][1][2].get<double>(), 360, 10);
    EXPECT_EQ(j["views"].size(), 12u);
    EXPECT_EQ(j["board"], kDefaultBoard);

    args = {"calibrate", "--json", "--board", kDefaultBoard};
    args.insert(args.end(), views.begin(), views.end());
    r = fima(args);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(r.out)["camera_matrix"], j["camera_matrix"]);
}

TEST_F(Cli, CalibrateRefusesBadInput) {
    ASSERT_EQ(fima({"generate", "--charuco", "--dpi", "60", "--out", path("board.png")}).exit_code, 0);
    const auto views = photographBoard(path("board.png"), 60, 2, dir_);
    cv::imwrite(path("blank.png"), cv::Mat(720, 1280, CV_8UC1, cv::Scalar(128)));
    cv::imwrite(path("small.png"), cv::Mat(480, 640, CV_8UC1, cv::Scalar(128)));
    std::ofstream(path("corrupt.png")) << "not an image";
    expectRefused({"calibrate", "--board", "charuco:9x6,dict=DICT_9X9", views[0]}, "unknown dictionary");
    expectRefused({"calibrate", views[0]}, "--board");
    expectRefused({"calibrate", "--board", kDefaultBoard}, "images");
    expectRefused({"calibrate", "--board", kDefaultBoard, "--min-views", "0", views[0]}, "--min-views");
    // The images do not allow a calibration: exit code 1, one line, no file.
    const auto failed = [&](const std::vector<std::string>& images, const std::string& fragment) {
        std::vector<std::string> args{"calibrate", "--board", kDefaultBoard, "-o", path("calib.json")};
        args.insert(args.end(), images.begin(), images.end());
        const CliRun r = fima(args);
        EXPECT_EQ(r.exit_code, 1) << r.err;
        EXPECT_EQ(r.err.rfind("fima: error: ", 0), 0u) << r.err;
        EXPECT_NE(r.err.find(fragment), std::string::npos) << r.err;
        EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
        EXPECT_FALSE(fs::exists(path("calib.json")));
    };
    failed({views[0], views[1]}, "only 2 of 2 views show enough of the board (need 5)");
    failed({path("blank.png"), path("blank.png")}, "no ChArUco board found in any of the 2 views");
    failed({views[0], path("small.png")}, "small.png is 640x480 but");
    failed({views[0], path("missing.png")}, "missing.png: no such file");
    failed({views[0], path("corrupt.png")}, "corrupt.png: not a PNG, JPEG, BMP, PNM, TIFF or WebP image");
}

// fima detect adds each pattern's pose when told the camera; bad camera options are refused.
TEST_F(Cli, DetectReportsThePoseOfARenderedPattern) {
    fima::marker::MarkerRequest r;
    r.payload = "DAH-pattern";
    const auto m = fima::marker::buildMarker(r).value();
    fima::sim::CameraModel cam;
    cam.fx = cam.fy = 900;
    fima::sim::SceneOptions so;
    so.noise_sigma = 2;
    so.blur_sigma_px = 0.6;
    const auto truth = fima::sim::facingPose(180, 12, -5, 20, {4, -3});
    const auto scene = fima::sim::renderScene(m, cam, truth, so);
    ASSERT_TRUE(scene.ok());
    const fs::path image = dir_ / "scene.png";
    ASSERT_TRUE(cv::imwrite(image.string(), scene->image));
    const fs::path docking = dir_ / "docking.json";
    std::ofstream(docking) << R"({"target": {"offset_mm": [0, 0, 100]}})";

    const auto run = fima({"detect", image.string(), "--json", "--intrinsics", "900,900,639.5,359.5", "--size", "5cm",
                           "--docking", docking.string()});
    ASSERT_EQ(run.exit_code, 0) << run.err;
    const auto j = nlohmann::json::parse(run.out);
    const auto& d = j.at("detections").at(0);
    ASSERT_EQ(d.at("type"), "dah");
    const auto& p = d.at("pose");
    EXPECT_EQ(p.at("status"), "valid");
    for (int i = 0; i < 3; ++i)
        EXPECT_NEAR(p.at("translation_mm").at(i).get<double>(), truth.translation[i], 0.3) << i;
    EXPECT_LT(p.at("rms_px").get<double>(), 0.5);
    EXPECT_EQ(p.at("points"), 16);
    ASSERT_TRUE(d.contains("docking"));
    // Without a camera, no pose is claimed.
    const auto plain = fima({"detect", image.string(), "--json"});
    ASSERT_EQ(plain.exit_code, 0);
    EXPECT_FALSE(nlohmann::json::parse(plain.out).at("detections").at(0).contains("pose"));
    // Bad camera options: exit code 2 and one line.
    for (const std::vector<std::string>& bad : {std::vector<std::string>{"--intrinsics", "900,900,639.5"},
                                                {"--intrinsics", "0,900,639.5,359.5"},
                                                {"--intrinsics", "a,b,c,d"},
                                                {"--calib", (dir_ / "missing.json").string()},
                                                {"--calib", docking.string()},
                                                {"--intrinsics", "900,900,1,1", "--calib", docking.string()},
                                                {"--intrinsics", "900,900,1,1", "--size", "-3mm"},
                                                {"--docking", image.string()},
                                                {"--docking", (dir_ / "missing.json").string()}}) {
        std::vector<std::string> args = {"detect", image.string()};
        args.insert(args.end(), bad.begin(), bad.end());
        const auto e = fima(args);
        EXPECT_EQ(e.exit_code, 2) << bad.front() << " " << bad.back();
        EXPECT_NE(e.err.find("fima: error:"), std::string::npos) << e.err;
    }
}

// --- read paths: dmbox, ids+registry (docs/detector.md "Read paths") ---

namespace {

// A rendered 50 mm pattern with some of its sub-markers covered by grey patches.
void renderCovered(const std::string& payload, const std::vector<std::string>& covered, const fs::path& file) {
    fima::marker::MarkerRequest r;
    r.payload = payload;
    const auto m = fima::marker::buildMarker(r).value();
    fima::sim::SceneOptions so;
    so.noise_sigma = 2;
    so.blur_sigma_px = 0.6;
    so.covered_quads = covered;
    const auto scene = fima::sim::renderScene(m, fima::sim::CameraModel{}, fima::sim::facingPose(220, 15, -5, 20), so);
    ASSERT_TRUE(scene.ok());
    ASSERT_TRUE(cv::imwrite(file.string(), scene->image));
}

std::vector<nlohmann::json> detectionsOf(const std::string& out) {
    const auto j = nlohmann::json::parse(out);
    return j.at("detections").get<std::vector<nlohmann::json>>();
}

} // namespace

TEST_F(Cli, DetectReadsByIdsWithARegistryAndSaysHow) {
    const fs::path ids_only = dir_ / "ids-only.png", full = dir_ / "full.png";
    renderCovered("ST-042", {"box_top_left", "box_bottom_right"}, ids_only);
    renderCovered("ST-042", {}, full);
    const auto paper = fima({"detect", "--json", full.string()});
    ASSERT_EQ(paper.exit_code, 0) << paper.err;
    ASSERT_EQ(detectionsOf(paper.out).size(), 1u);
    EXPECT_EQ(detectionsOf(paper.out)[0].at("read_by"), "dm+aruco");

    EXPECT_TRUE(detectionsOf(fima({"detect", "--json", ids_only.string()}).out).empty()) << "no registry";
    std::ofstream(path("plant.txt")) << "ST-001\r\nST-042\r\n\r\nST-777\r\n";
    std::ofstream(path("plant.csv")) << "payload,file\nST-001,a\n\"ST-042\",b\n";
    for (const char* registry : {"plant.txt", "plant.csv"}) {
        const auto r = fima({"detect", "--json", ids_only.string(), "--registry", path(registry)});
        ASSERT_EQ(r.exit_code, 0) << r.err;
        EXPECT_TRUE(r.err.empty()) << r.err;
        const auto d = detectionsOf(r.out);
        ASSERT_EQ(d.size(), 1u) << registry;
        EXPECT_EQ(d[0].at("payload"), "ST-042");
        EXPECT_EQ(d[0].at("read_by"), "ids+registry");
        EXPECT_EQ(d[0].at("found"), nlohmann::json({"aruco_top_right", "aruco_bottom_left"}));
    }
    // A registry of another K names nothing for these ids.
    const auto other_k = fima({"detect", "--json", ids_only.string(), "--registry", path("plant.txt"), "-K", "1000"});
    EXPECT_TRUE(detectionsOf(other_k.out).empty());

    // Payloads that share an id pair: warned about, and never read by their ids.
    const auto c = fima::test::findIdCollision("ST-");
    ASSERT_TRUE(c);
    const fs::path collided = dir_ / "collided.png";
    renderCovered(c->first, {"box_top_left", "box_bottom_right"}, collided);
    std::ofstream(path("collide.txt")) << c->first << "\n" << c->second << "\n";
    const auto refused = fima({"detect", "--json", collided.string(), "--registry", path("collide.txt")});
    EXPECT_EQ(refused.exit_code, 0);
    EXPECT_NE(refused.err.find("share the ids"), std::string::npos) << refused.err;
    EXPECT_TRUE(detectionsOf(refused.out).empty());

    std::ofstream(path("bad.txt")) << "ST-001\n\xff\xfe\n";
    expectRefused({"detect", ids_only.string(), "--registry", path("bad.txt")}, "bad.txt:2:");
    std::ofstream(path("empty.txt")) << "\n\n";
    expectRefused({"detect", ids_only.string(), "--registry", path("empty.txt")}, "no payloads");
    expectRefused({"detect", ids_only.string(), "--registry", path("missing.txt")}, "cannot read the registry");
}

TEST_F(Cli, DetectReadsABoxedDataMatrixAloneUnlessTold) {
    const fs::path dm_only = dir_ / "dm-only.png";
    renderCovered("ST-042", {"aruco_top_right", "aruco_bottom_left"}, dm_only);
    const auto r = fima({"detect", "--json", dm_only.string()});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto d = detectionsOf(r.out);
    ASSERT_EQ(d.size(), 1u);
    EXPECT_EQ(d[0].at("payload"), "ST-042");
    EXPECT_EQ(d[0].at("read_by"), "dmbox");
    const auto human = fima({"detect", dm_only.string()});
    EXPECT_NE(human.out.find("'ST-042' by dmbox"), std::string::npos) << human.out;
    EXPECT_TRUE(detectionsOf(fima({"detect", "--json", "--no-dm-box-alone", dm_only.string()}).out).empty());
}

TEST_F(Cli, CsvWarnsWhenTwoPayloadsShareTheirIds) {
    const auto c = fima::test::findIdCollision("ST-");
    ASSERT_TRUE(c);
    std::ofstream(path("stations.csv")) << "payload\n" << c->first << "\nST-UNIQUE\n" << c->second << "\n";
    const CliRun r = fima({"generate", "--csv", path("stations.csv"), "--out-dir", path("out"), "--format", "svg"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.err.find("warning: " + path("stations.csv") + ":4: '" + c->second + "' has the same ids"),
              std::string::npos)
        << r.err;
    EXPECT_NE(r.err.find("'" + c->first + "'"), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}
