#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include <opencv2/aruco.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/marker/tag36h10.hpp"
#include "tests/support/peers.hpp"
#include "tests/support/test_data.hpp"

using namespace fima::marker;

TEST(Tag36h10, CorrectsFourBitsUnlikeOpenCvsStockDictionary) {
    const auto& d = tag36h10Dictionary();
    EXPECT_EQ(d->bytesList.rows, kTag36h10Size);
    EXPECT_EQ(d->markerSize, 6);
    EXPECT_EQ(d->maxCorrectionBits, 4);
    EXPECT_EQ(cv::aruco::getPredefinedDictionary(cv::aruco::DICT_APRILTAG_36h10)->maxCorrectionBits, 0);
}

TEST(Tag36h10, IsOpenCvsDictionaryRotated180Degrees) {
    const auto stock = cv::aruco::getPredefinedDictionary(cv::aruco::DICT_APRILTAG_36h10);
    for (int id : {0, 1, 134, 479, 2319}) {
        cv::Mat ours, theirs;
        tag36h10Dictionary()->drawMarker(id, 80, ours);
        stock->drawMarker(id, 80, theirs);
        cv::rotate(theirs, theirs, cv::ROTATE_180);
        EXPECT_EQ(cv::norm(ours, theirs, cv::NORM_INF), 0) << id;
    }
}

TEST(Tag36h10, MarkerGridHasItsBlackBorder) {
    const ModuleGrid g = tag36h10Marker(134).value();
    ASSERT_EQ(g.size(), 8);
    for (int i = 0; i < 8; ++i) {
        EXPECT_TRUE(g.black(0, i) && g.black(7, i) && g.black(i, 0) && g.black(i, 7));
    }
    EXPECT_FALSE(tag36h10Marker(-1).ok());
    EXPECT_FALSE(tag36h10Marker(2320).ok());
}

// Every FiMa marker equals AprilRobotics' canonical image (ids 0..2319) and its codebook.
TEST(Tag36h10, EqualsAprilRoboticsImagesAndCodebook) {
    FIMA_REQUIRE_SHARED_DATA(data);
    const auto dir = data / "reference" / "tag36h10";
    std::ifstream codebook(dir / "tag36h10_codebook.txt");
    ASSERT_TRUE(codebook) << "missing codebook in " << dir;
    int checked = 0;
    std::string line;
    while (std::getline(codebook, line)) {
        if (line.empty() || line[0] == '#') continue;
        std::istringstream in(line);
        int id = -1;
        std::string code, grid;
        in >> id >> code >> grid;
        if (id < 0 || grid.size() != 36) continue;
        const ModuleGrid g = tag36h10Marker(id).value();
        for (int k = 0; k < 36; ++k) {
            ASSERT_EQ(g.black(1 + k / 6, 1 + k % 6), grid[static_cast<std::size_t>(k)] == '0') << "id " << id;
        }
        char name[32];
        std::snprintf(name, sizeof name, "tag36_10_%05d.png", id);
        const cv::Mat img = cv::imread((dir / name).string(), cv::IMREAD_GRAYSCALE);
        ASSERT_EQ(img.size(), cv::Size(10, 10)) << name;
        for (int r = 0; r < 8; ++r) {
            for (int c = 0; c < 8; ++c)
                ASSERT_EQ(img.at<uchar>(r + 1, c + 1) < 128, g.black(r, c)) << name;
        }
        ++checked;
    }
    EXPECT_EQ(checked, kTag36h10Size);
}

// The canonical images, scaled up, decode to their id with FiMa's dictionary at distance 0, and
// libapriltag puts corner 0 where FiMa does.
TEST(Tag36h10, CanonicalImagesDecodeWithOurDictionary) {
    FIMA_REQUIRE_SHARED_DATA(data);
    const auto dir = data / "reference" / "tag36h10";
    for (int id : {0, 7, 134, 479, 1000, 2022, 2319}) {
        char name[32];
        std::snprintf(name, sizeof name, "tag36_10_%05d.png", id);
        cv::Mat img = cv::imread((dir / name).string(), cv::IMREAD_GRAYSCALE);
        ASSERT_FALSE(img.empty()) << name;
        cv::resize(img, img, {200, 200}, 0, 0, cv::INTER_NEAREST);
        cv::copyMakeBorder(img, img, 20, 20, 20, 20, cv::BORDER_CONSTANT, cv::Scalar(255));
        std::vector<std::vector<cv::Point2f>> corners;
        std::vector<int> ids;
        cv::aruco::detectMarkers(img, tag36h10Dictionary(), corners, ids);
        ASSERT_EQ(ids, std::vector<int>{id}) << name;
        // The image's black border starts at 20 + 20 = 40 px: corner 0 is its top-left.
        EXPECT_NEAR(corners[0][0].x, 39.5, 1.0);
        EXPECT_NEAR(corners[0][0].y, 39.5, 1.0);
        const auto tags = fima::test::apriltagTag36h10(img);
        ASSERT_EQ(tags.size(), 1u);
        EXPECT_EQ(tags[0].id, id);
        EXPECT_EQ(tags[0].hamming, 0);
        EXPECT_LT(cv::norm(tags[0].corners[0] - cv::Point2d(corners[0][0])), 1.0);
        EXPECT_LT(cv::norm(tags[0].corners[2] - cv::Point2d(corners[0][2])), 1.0);
    }
}
