// core/geometry against the OpenCV functions it replaces (which allocate on every call): the same
// polygons as cv::approxPolyDP and cv::convexHull, the same homographies as
// cv::getPerspectiveTransform (and a least-squares fit at least as close as cv::findHomography's),
// the same pixels as cv::warpPerspective.
#include <gtest/gtest.h>

#include <random>
#include <span>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/dah/pattern_combiner.hpp"
#include "core/geometry/polygon.hpp"
#include "core/geometry/warp.hpp"

#include "tests/support/binary_images.hpp"

using namespace fima;
using fima::testing::binaryImages;

TEST(Polygon, SameAsApproxPolyDPAndConvexHull) {
    std::vector<cv::Point> ours, theirs, hull_ours, hull_theirs;
    std::vector<cv::Vec2i> stack;
    geometry::HullScratch hull_scratch;
    int compared = 0;
    for (const cv::Mat& img : binaryImages()) {
        std::vector<std::vector<cv::Point>> contours;
        cv::findContours(img.clone(), contours, cv::RETR_TREE, cv::CHAIN_APPROX_SIMPLE);
        for (std::size_t i = 0; i < contours.size(); ++i) {
            const std::vector<cv::Point>& contour = contours[i];
            const std::span<const cv::Point> c(contour);
            const double perimeter = cv::arcLength(contour, true);
            for (double f : {0.01, 0.015, 0.03, 0.05}) {
                cv::approxPolyDP(contour, theirs, f * perimeter, true);
                geometry::approxClosedPolygon(c, f * perimeter, ours, stack);
                ASSERT_EQ(ours, theirs) << "contour " << i << " eps " << f;
            }
            cv::convexHull(contour, hull_theirs);
            geometry::convexHullOf(c, hull_ours, hull_scratch);
            ASSERT_EQ(hull_ours, hull_theirs) << "contour " << i << " of " << img.size();
            cv::approxPolyDP(hull_theirs, theirs, 0.01 * perimeter, true);
            geometry::approxClosedPolygon(hull_ours, 0.01 * perimeter, ours, stack);
            ASSERT_EQ(ours, theirs);
            ++compared;
        }
    }
    EXPECT_GT(compared, 4000);
}

TEST(Homography, AsGetPerspectiveTransformAndFindHomography) {
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(-1, 1);
    for (int k = 0; k < 200; ++k) {
        std::array<cv::Point2f, 4> from, to;
        for (std::size_t i = 0; i < 4; ++i) {
            from[i] = cv::Point2f(i == 1 || i == 2 ? 8.F : 0.F, i >= 2 ? -8.F : 0.F) + cv::Point2f(u(rng), u(rng));
            to[i] = cv::Point2f(300, 200) + from[i] * (20 + 5 * u(rng)) + cv::Point2f(8 * u(rng), 8 * u(rng));
        }
        const cv::Matx33d ours = geometry::perspectiveTransform(from, to);
        const cv::Matx33d theirs(cv::getPerspectiveTransform(from.data(), to.data()));
        EXPECT_LE(cv::norm(ours - theirs), 1e-9 * cv::norm(theirs));

        // Twelve noisy correspondences: a least-squares fit at least as close as cv::findHomography's
        // (whose Levenberg-Marquardt stops after 10 iterations), within 0.25 px of it (noise 0.3 px).
        std::vector<cv::Point2f> world, image;
        for (int i = 0; i < 12; ++i) {
            const cv::Point2f w(10 * u(rng), 10 * u(rng));
            const cv::Vec3d p = theirs * cv::Vec3d(w.x, w.y, 1);
            world.push_back(w);
            image.emplace_back(static_cast<float>(p[0] / p[2]) + 0.3F * u(rng),
                               static_cast<float>(p[1] / p[2]) + 0.3F * u(rng));
        }
        const cv::Matx33d fit = detect::fitHomography(world.data(), image.data(), 12);
        const cv::Matx33d cvfit(cv::findHomography(world, image, 0));
        double sq_ours = 0, sq_theirs = 0;
        for (std::size_t i = 0; i < world.size(); ++i) {
            const cv::Vec3d a = fit * cv::Vec3d(world[i].x, world[i].y, 1);
            const cv::Vec3d b = cvfit * cv::Vec3d(world[i].x, world[i].y, 1);
            const cv::Point2d pa(a[0] / a[2], a[1] / a[2]), pb(b[0] / b[2], b[1] / b[2]);
            EXPECT_LT(cv::norm(pa - pb), 0.25);
            sq_ours += std::pow(cv::norm(pa - cv::Point2d(image[i])), 2);
            sq_theirs += std::pow(cv::norm(pb - cv::Point2d(image[i])), 2);
        }
        EXPECT_LE(sq_ours, sq_theirs * (1 + 1e-6) + 1e-12);
    }
}

TEST(Warp, SameAsWarpPerspective) {
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> u(-1, 1);
    cv::Mat src(90, 160, CV_8UC1), ours;
    cv::randu(src, 0, 256);
    cv::GaussianBlur(src, src, {0, 0}, 1.5);
    for (int k = 0; k < 300; ++k) {
        const int side = k % 3 == 0 ? 96 : k % 3 == 1 ? 80 : 33 + k % 50;
        std::array<cv::Point2f, 4> dst{cv::Point2f(8, 8), cv::Point2f(side - 9.F, 8),
                                       cv::Point2f(side - 9.F, side - 9.F), cv::Point2f(8, side - 9.F)};
        std::array<cv::Point2f, 4> quad;
        const cv::Point2f c(80 + 60 * u(rng), 45 + 40 * u(rng));
        const float s = 10 + 30 * std::abs(u(rng));
        for (std::size_t i = 0; i < 4; ++i)
            quad[i] = c + cv::Point2f((i == 1 || i == 2 ? s : -s) + 4 * u(rng), (i >= 2 ? s : -s) + 4 * u(rng));
        const cv::Matx33d h = geometry::perspectiveTransform(dst, quad);
        cv::Mat theirs;
        cv::warpPerspective(src, theirs, h, {side, side}, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                            cv::BORDER_REPLICATE);
        geometry::warpPerspectiveLinear(src, ours, h, {side, side});
        ASSERT_EQ(cv::countNonZero(ours != theirs), 0) << "case " << k << " side " << side;
    }
}
