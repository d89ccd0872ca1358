// dm mode on synthetic hard photos of bare Data Matrix symbols (tests/support/dm_photos.hpp:
// perspective and lens distortion, modules of uneven width, low contrast under uneven light,
// damage; blur, noise and JPEG on all), against stock ZXing 1.4 on the same whole images.
#include <gtest/gtest.h>

#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "core/detect/contours.hpp"
#include "core/detect/datamatrix/dm_clock_grid.hpp"
#include "core/detect/detector.hpp"
#include "tests/support/dm_photos.hpp"

using namespace fima;

// More reads than stock ZXing by a clear margin, and not one wrong text.
TEST(DmPhotos, ReadsMoreHardPhotosThanStockZxing) {
    const auto photos = fima::testing::renderDmPhotos(6, 11);
    ASSERT_GE(photos.size(), 28U);
    detect::DetectorOptions options;
    options.mode = detect::DetectMode::DataMatrix;
    options.min_marker_side_px = 8;
    detect::Detector detector(options);
    detect::DetectionResult result;
    int ours = 0, zxing = 0, wrong = 0;
    for (const auto& p : photos) {
        detector.detect(p.image, result);
        bool read = false;
        for (const auto& d : result.data_matrices) {
            read = read || d.text == p.text;
            wrong += d.text == p.text ? 0 : 1;
        }
        ours += read ? 1 : 0;
        zxing += fima::testing::zxingStockRead(p.image) == p.text ? 1 : 0;
    }
    std::printf("%zu photos: fima dm %d, stock ZXing 1.4 %d, fima wrong %d\n", photos.size(), ours, zxing, wrong);
    EXPECT_EQ(wrong, 0);
    EXPECT_GE(ours, 2 * zxing);
    EXPECT_GE(ours, zxing + 10);
}

// The finder-pattern read alone (read_bare_by_finder) adds reads to dm mode without it.
TEST(DmPhotos, TheFinderReadAddsReads) {
    const auto photos = fima::testing::renderDmPhotos(6, 11);
    auto count = [&](bool finder) {
        detect::DetectorOptions options;
        options.mode = detect::DetectMode::DataMatrix;
        options.min_marker_side_px = 8;
        options.read_bare_by_finder = finder;
        detect::Detector detector(options);
        detect::DetectionResult result;
        int n = 0;
        for (const auto& p : photos) {
            detector.detect(p.image, result);
            for (const auto& d : result.data_matrices)
                n += d.text == p.text ? 1 : 0;
        }
        return n;
    };
    const int with = count(true), without = count(false);
    std::printf("with the finder read %d, without %d\n", with, without);
    EXPECT_GE(with, without + 5);
}

// A frame of a hundred blobs of ink with three holes each (a textured or hostile scene): at most
// kMaxBareOutlines of them become outlines for the finder search.
TEST(DmPhotos, BareOutlinesAreCappedPerFrame) {
    cv::Mat binary(10 * 64, 10 * 64, CV_8UC1, cv::Scalar(0));
    for (int k = 0; k < 100; ++k) {
        const int x = (k % 10) * 64 + 8, y = (k / 10) * 64 + 8;
        // Round, so that its border is not four points of a straight-run chain.
        cv::circle(binary, cv::Point(x + 24, y + 24), 24, cv::Scalar(255), cv::FILLED);
        for (int h = 0; h < 3; ++h)
            cv::circle(binary, cv::Point(x + 11 + 13 * h, y + 24), 5, cv::Scalar(0), cv::FILLED);
    }
    std::vector<detect::ContourTree> trees(1);
    detect::findContourTree(binary, trees[0]);
    std::vector<detect::Quad> outlines;
    detect::bareSymbolOutlines(trees, {0}, 16, outlines);
    EXPECT_EQ(outlines.size(), detect::kMaxBareOutlines);
}
