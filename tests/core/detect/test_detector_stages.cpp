// The detector's stages 1-3 against the OpenCV functions they replace (which allocate on every
// call): the same contours and hierarchy as cv::findContours, the same binaries as
// cv::adaptiveThreshold, the same pyramid levels as cv::resize(INTER_AREA), the canonical cells'
// means of cv::warpPerspective's canonical image. The geometry's own (polygons, homographies) are
// in tests/core/geometry.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/candidates.hpp"
#include "core/detect/canonical.hpp"
#include "core/detect/contours.hpp"
#include "core/detect/workspace.hpp"
#include "core/geometry/warp.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"

#include "tests/support/binary_images.hpp"

using namespace fima;
using fima::testing::binaryImages;

namespace {

// findContourTree on `img` into `tree` gives cv::findContours' contours (RETR_TREE,
// CHAIN_APPROX_SIMPLE) in its order with its hierarchy.
void expectContoursAsOpenCV(const cv::Mat& img, detect::ContourTree& tree) {
    std::vector<std::vector<cv::Point>> contours;
    std::vector<cv::Vec4i> hierarchy;
    cv::findContours(img, contours, hierarchy, cv::RETR_TREE, cv::CHAIN_APPROX_SIMPLE);
    detect::findContourTree(img, tree);
    ASSERT_EQ(tree.size(), static_cast<int>(contours.size())) << img.size();
    for (int i = 0; i < tree.size(); ++i) {
        const auto c = tree.contour(i);
        ASSERT_EQ(std::vector<cv::Point>(c.begin(), c.end()), contours[static_cast<std::size_t>(i)])
            << "contour " << i << " of " << img.size();
        ASSERT_EQ(tree.hierarchy[static_cast<std::size_t>(i)], hierarchy[static_cast<std::size_t>(i)])
            << "contour " << i << " of " << img.size();
    }
}

} // namespace

TEST(ContourTree, SameContoursAndHierarchyAsOpenCV) {
    detect::ContourTree tree;
    int total = 0;
    std::vector<cv::Mat> images = binaryImages();
    // Rows of every length around the raster scan's 64-pixel words (and its 8-pixel steps).
    std::mt19937 rng(3);
    for (const int w : {1, 2, 7, 8, 9, 63, 64, 65, 127, 128, 129, 200}) {
        cv::Mat noise(23, w, CV_8UC1);
        cv::randu(noise, 0, 256);
        cv::Mat img;
        cv::threshold(noise, img, 100 + static_cast<double>(rng() % 60), 255, cv::THRESH_BINARY);
        images.push_back(img);
    }
    for (const cv::Mat& img : images) {
        expectContoursAsOpenCV(img, tree);
        if (::testing::Test::HasFatalFailure()) return;
        total += tree.size();
    }
    EXPECT_GT(total, 4000); // the images exercise the tracer
}

// The tracer labels with 16 bits while the borders fit them (32,765) and traces again with 32 bits
// where they do not: 40,000 specks and rings (a speck in every other ring) are traced as
// cv::findContours traces them, and the next small image with 16 bits again.
TEST(ContourTree, MoreBordersThanSixteenBitLabelsHoldAsOpenCV) {
    cv::Mat specks = cv::Mat::zeros(400, 400, CV_8UC1);
    for (int y = 0; y < specks.rows; y += 2)
        for (int x = 0; x < specks.cols; x += 2)
            specks.at<std::uint8_t>(y, x) = 255;
    cv::Mat rings = cv::Mat::zeros(420, 420, CV_8UC1);
    for (int y = 1; y + 4 < rings.rows; y += 5) {
        for (int x = 1; x + 4 < rings.cols; x += 5) {
            cv::rectangle(rings, cv::Rect(x, y, 4, 4), cv::Scalar(255), 1);
            if ((x + y) % 2 == 0) rings.at<std::uint8_t>(y + 1, x + 1) = 255;
        }
    }
    detect::ContourTree tree;
    for (const cv::Mat& img : {specks, rings, binaryImages().front()}) {
        expectContoursAsOpenCV(img, tree);
        if (::testing::Test::HasFatalFailure()) return;
    }
    EXPECT_FALSE(tree.labels.empty()); // the 32-bit labels were needed
}

TEST(Preprocess, ThresholdAndPyramidAsOpenCV) {
    std::mt19937 rng(3);
    detect::ThresholdScratch scratch;
    cv::Mat ours;
    for (int k = 0; k < 12; ++k) {
        const int w = 20 + static_cast<int>(rng() % 300), h = 20 + static_cast<int>(rng() % 200);
        cv::Mat img(h, w, CV_8UC1);
        cv::randu(img, 0, 256);
        if (k % 2 == 0) cv::GaussianBlur(img, img, {0, 0}, 3);
        for (int window : {3, 15, 25, 41, 201, 301}) {
            for (double offset : {7.0, 0.0, -3.5, 2.5}) {
                detect::DetectorOptions o;
                o.threshold_window = window;
                o.threshold_offset = offset;
                cv::Mat theirs;
                cv::adaptiveThreshold(img, theirs, 255, cv::ADAPTIVE_THRESH_MEAN_C, cv::THRESH_BINARY_INV, window,
                                      offset);
                detect::binarize(img, o, ours, scratch);
                ASSERT_EQ(cv::countNonZero(ours != theirs), 0) << img.size() << " window " << window << " C " << offset;
            }
        }
        detect::ImagePyramid pyramid;
        detect::buildPyramid(img, 5, pyramid);
        for (std::size_t l = 1; l < pyramid.levels.size(); ++l) {
            cv::Mat theirs;
            const cv::Mat& prev = pyramid.levels[l - 1];
            // An odd last row or column left out: each level an exact half of the one before.
            const cv::Mat even = prev(cv::Rect(0, 0, prev.cols / 2 * 2, prev.rows / 2 * 2));
            cv::resize(even, theirs, {prev.cols / 2, prev.rows / 2}, 0, 0, cv::INTER_AREA);
            ASSERT_EQ(cv::countNonZero(pyramid.levels[l] != theirs), 0) << prev.size();
        }
    }
}

// canonicalCellMeans samples only the cells' middles, in floating point: each mean within 0.75
// grey levels of the same pixels' mean in cv::warpPerspective's canonical image of the level it
// chose (OpenCV rounds each pixel, up to 0.5, and its coordinates to 1/32 px; under 0.5 at worst
// here), for quads of every size on every level, the image's border included.
TEST(Canonical, CellMeansAsWarpPerspectivesCanonicalImage) {
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> u(-1, 1);
    cv::Mat frame(360, 640, CV_8UC1);
    cv::randu(frame, 0, 256);
    cv::GaussianBlur(frame, frame, {0, 0}, 2.0);
    detect::ImagePyramid pyramid;
    detect::buildPyramid(frame, 5, pyramid);
    const detect::CanonicalGrid grid{10, 1, 8};
    std::array<float, 100> means{};
    double worst = 0;
    std::array<int, 5> levels{};
    for (int k = 0; k < 300; ++k) {
        const cv::Point2f c(320 + 330 * u(rng), 180 + 190 * u(rng)); // some quads over the border
        const float s = 10 + 150 * std::abs(u(rng));
        detect::Quad quad;
        for (std::size_t i = 0; i < 4; ++i) {
            quad[i] =
                c + cv::Point2f((i == 1 || i == 2 ? s : -s) + 0.2F * s * u(rng), (i >= 2 ? s : -s) + 0.2F * s * u(rng));
        }
        const int level = detect::canonicalCellMeans(pyramid, quad, grid, 32, means);
        ++levels[static_cast<std::size_t>(level)];
        // The reference: the whole canonical image as cv::warpPerspective makes it.
        const double scale = pyramid.scale(level);
        const int side = grid.grid * grid.px;
        const auto lo = static_cast<float>(grid.px - 0.5), hi = static_cast<float>(side - grid.px - 0.5);
        std::array<cv::Point2f, 4> dst{cv::Point2f(lo, lo), cv::Point2f(hi, lo), cv::Point2f(hi, hi),
                                       cv::Point2f(lo, hi)};
        std::array<cv::Point2f, 4> src;
        for (std::size_t i = 0; i < 4; ++i) {
            src[i] = cv::Point2f(static_cast<float>((quad[i].x + 0.5) / scale - 0.5),
                                 static_cast<float>((quad[i].y + 0.5) / scale - 0.5));
        }
        cv::Mat canonical;
        cv::warpPerspective(pyramid.levels[static_cast<std::size_t>(level)], canonical,
                            geometry::perspectiveTransform(dst, src), {side, side},
                            cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
        for (int r = 0; r < grid.grid; ++r) {
            for (int col = 0; col < grid.grid; ++col) {
                const cv::Rect middle(col * grid.px + 2, r * grid.px + 2, 4, 4);
                const double expected = cv::mean(canonical(middle))[0];
                const double got = means[static_cast<std::size_t>(r * grid.grid + col)];
                worst = std::max(worst, std::abs(got - expected));
                ASSERT_NEAR(got, expected, 0.75) << "quad " << k << " cell " << r << "," << col << " level " << level;
            }
        }
    }
    EXPECT_GT(levels[0] + levels[1], 30);
    EXPECT_GT(levels[2] + levels[3], 30);
    std::printf("canonical cell means: worst %.3f grey levels from warpPerspective's\n", worst);
}

// A dark frame corner's contour runs along the image's edge: a quad with a side there has no
// quiet zone in view, so the filter drops it on every level (the margin counts from the centre
// of the level's outermost pixels, 3.5 px in from the frame's edge on level 3), and keeps the
// same quad a few level pixels in.
// The same along the far edges, where a level's side is odd on the way down (1080 rows: 135 at
// level 3, so level 4's 67 rows cover the frame's first 1072).
TEST(Filter, DropsQuadsAlongTheImageEdgeOnEveryLevel) {
    const detect::DetectorOptions options;
    for (const cv::Size frame : {cv::Size(1280, 720), cv::Size(1920, 1080)}) {
        for (int level = 1; (frame.height >> level) >= 60; ++level) {
            const cv::Size size(frame.width >> level, frame.height >> level);
            const int side = 40;
            for (const int in : {0, 3}) {
                for (const bool far : {false, true}) { // the left edge, or the bottom one
                    const int x0 = far ? 20 : in, y0 = far ? size.height - side - in : 20;
                    cv::Mat binary = cv::Mat::zeros(size, CV_8UC1);
                    cv::rectangle(binary, cv::Rect(x0, y0, side, side), cv::Scalar(255), -1);
                    cv::rectangle(binary, cv::Rect(x0 + 10, y0 + 10, side - 20, side - 20), cv::Scalar(0), -1);
                    std::vector<detect::ContourTree> trees(1);
                    detect::findContourTree(binary, trees[0]);
                    detect::FilterScratch scratch;
                    detect::Candidates out;
                    detect::filterContours(trees, {level}, frame, options, scratch, out);
                    EXPECT_EQ(out.arucos.size() + out.dm_regions.size(), in == 0 ? 0U : 1U)
                        << frame << " level " << level << ", square " << in << " px from the "
                        << (far ? "bottom" : "left") << " edge";
                }
            }
        }
    }
}
