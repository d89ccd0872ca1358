// core/geometry against the OpenCV functions it replaces (which allocate on every call): the same
// polygons as cv::approxPolyDP and cv::convexHull, the same homographies as
// cv::getPerspectiveTransform (and a least-squares fit at least as close as cv::findHomography's),
// a Huber line fit reaching cv::fitLine's minimum.
#include <gtest/gtest.h>

#include <limits>
#include <random>
#include <span>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/dah/pattern_combiner.hpp"
#include "core/geometry/line_fit.hpp"
#include "core/geometry/polygon.hpp"
#include "core/geometry/quad.hpp"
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

// The closed-form square-to-quad homography as the linear system's: perspective quads and
// parallelograms (no projective part), each matrix within 1e-9 of getPerspectiveTransform's.
TEST(Homography, UnitSquareToAsGetPerspectiveTransform) {
    std::mt19937 rng(6);
    std::uniform_real_distribution<float> u(-1, 1);
    const std::array<cv::Point2f, 4> unit{cv::Point2f(0, 0), cv::Point2f(1, 0), cv::Point2f(1, 1), cv::Point2f(0, 1)};
    for (int k = 0; k < 300; ++k) {
        std::array<cv::Point2f, 4> quad;
        const cv::Point2f c(640 * std::abs(u(rng)), 360 * std::abs(u(rng)));
        const float s = 5 + 200 * std::abs(u(rng));
        for (std::size_t i = 0; i < 4; ++i)
            quad[i] = c + cv::Point2f(i == 1 || i == 2 ? s : -s, i >= 2 ? s : -s) * 0.5F;
        if (k % 3 != 0) { // a perspective quad (every third stays a square: a parallelogram)
            for (auto& p : quad)
                p += cv::Point2f(0.3F * s * u(rng), 0.3F * s * u(rng));
        }
        const cv::Matx33d theirs(cv::getPerspectiveTransform(unit.data(), quad.data()));
        const cv::Matx33d ours = geometry::unitSquareTo(quad);
        EXPECT_LE(cv::norm(ours - theirs), 1e-9 * cv::norm(theirs)) << "quad " << k;
    }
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

// Edge points as refineQuad finds them (6-24 along a side of 16-200 px, 0.25 px of noise), none to
// a third of them, from one end, displaced 2-10 px to one side (an occluder across the edge): the
// fitted line is as near the true one as cv::fitLine's, at both ends of the side (the median and
// the tail of 2000 fits; measured: median 0.29 px against 0.47, 99th percentile 7.0 against 7.1).
TEST(LineFit, AsNearTheEdgeAsFitLine) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> unit(0, 1);
    std::normal_distribution<float> noise(0, 0.25F);
    std::vector<float> weights;
    std::vector<double> ours_off, theirs_off;
    int with_outliers = 0;
    for (int trial = 0; trial < 2000; ++trial) {
        const float angle = unit(rng) * 6.2832F, length = 16 + unit(rng) * 184;
        const cv::Point2f a(100 + unit(rng) * 400, 100 + unit(rng) * 400), dir(std::cos(angle), std::sin(angle));
        const cv::Point2f normal(-dir.y, dir.x);
        const int count = 6 + static_cast<int>(unit(rng) * 19);
        const int outliers = static_cast<int>(unit(rng) * static_cast<float>(count) / 3);
        with_outliers += outliers > 0 ? 1 : 0;
        std::vector<cv::Point2f> points;
        for (int i = 0; i < count; ++i) {
            const float t = length * (0.1F + 0.8F * static_cast<float>(i) / static_cast<float>(count - 1));
            const float off = noise(rng) + (i < outliers ? 2 + unit(rng) * 8 : 0.0F);
            points.push_back(a + dir * t + normal * off);
        }
        // How far a line is from the true one, the farther of the side's two ends.
        auto offset = [&](const cv::Vec4f& l) {
            double worst = 0;
            for (const cv::Point2f p : {a + dir * (0.1F * length), a + dir * (0.9F * length)}) {
                const double det = l[0] * normal.y - l[1] * normal.x;
                worst = std::max(worst, std::abs(((p.x - l[2]) * l[1] - (p.y - l[3]) * l[0]) / det));
            }
            return worst;
        };
        cv::Vec4f theirs;
        cv::fitLine(points, theirs, cv::DIST_HUBER, 0, 0.01, 0.01);
        const cv::Vec4f ours = geometry::fitLineHuber(points, weights);
        EXPECT_NEAR(std::hypot(ours[0], ours[1]), 1.0, 1e-5);
        ours_off.push_back(offset(ours));
        theirs_off.push_back(offset(theirs));
    }
    ASSERT_GT(with_outliers, 1000);
    std::sort(ours_off.begin(), ours_off.end());
    std::sort(theirs_off.begin(), theirs_off.end());
    for (const double q : {0.5, 0.9, 0.99}) {
        const auto k = static_cast<std::size_t>(q * static_cast<double>(ours_off.size()));
        EXPECT_LE(ours_off[k], 1.05 * theirs_off[k] + 0.01)
            << "quantile " << q << ": " << ours_off[k] << " px against cv::fitLine's " << theirs_off[k];
    }
}

// bilinearAt clamps to the image, a coordinate that is not a number (a degenerate homography's)
// included: to the first column or row, never to an index computed from NaN.
TEST(Bilinear, ClampsOutsideAndNotANumber) {
    cv::Mat img(4, 5, CV_8UC1);
    for (int y = 0; y < img.rows; ++y) {
        for (int x = 0; x < img.cols; ++x)
            img.at<uchar>(y, x) = static_cast<uchar>(10 * y + x);
    }
    const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
    EXPECT_FLOAT_EQ(geometry::bilinearAt(img, nan, nan), 0);
    EXPECT_FLOAT_EQ(geometry::bilinearAt(img, -inf, 1), 10);
    EXPECT_NEAR(geometry::bilinearAt(img, inf, nan), 4, 0.02);     // the last column, first row
    EXPECT_NEAR(geometry::bilinearAt(img, 1.5, 2.25), 24.0, 1e-4); // 10 * 2.25 + 1.5
    EXPECT_NEAR(geometry::bilinearInside(img.data, static_cast<std::ptrdiff_t>(img.step), 1.5F, 2.25F), 24.0F, 1e-4);
}
