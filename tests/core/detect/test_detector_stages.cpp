// The detector's stages 1 and 2 against the OpenCV functions they replace (which allocate on every
// call): the same contours and hierarchy as cv::findContours, the same binaries as
// cv::adaptiveThreshold, the same pyramid levels as cv::resize(INTER_AREA). The geometry's own
// (polygons, homographies, warps) are in tests/core/geometry.
#include <gtest/gtest.h>

#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/candidates.hpp"
#include "core/detect/contours.hpp"
#include "core/detect/workspace.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"

#include "tests/support/binary_images.hpp"

using namespace fima;
using fima::testing::binaryImages;

TEST(ContourTree, SameContoursAndHierarchyAsOpenCV) {
    detect::ContourTree tree;
    int total = 0;
    for (const cv::Mat& img : binaryImages()) {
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
        total += tree.size();
    }
    EXPECT_GT(total, 4000); // the images exercise the tracer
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
        for (int window : {3, 15, 25, 41, 201}) {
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
            cv::resize(prev, theirs, {prev.cols / 2, prev.rows / 2}, 0, 0, cv::INTER_AREA);
            ASSERT_EQ(cv::countNonZero(pyramid.levels[l] != theirs), 0) << prev.size();
        }
    }
}
