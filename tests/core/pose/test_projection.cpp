// The pose refinement's projection: the closed form against cv::projectPoints (pixels and the
// pose Jacobian), the Jacobian against finite differences, and the fallback for long distortion.
#include <gtest/gtest.h>

#include <random>

#include <opencv2/calib3d.hpp>

#include "core/pose/projection.hpp"

using namespace fima;

namespace {

struct Case {
    std::vector<cv::Point3d> object;
    pose::RigidTransform pose;
};

// A 50 mm target's corners seen from 60-400 mm at tilts up to ~60 degrees, off-centre.
Case randomCase(std::mt19937& rng) {
    std::uniform_real_distribution<double> u(-1, 1);
    Case c;
    for (int i = 0; i < 16; ++i)
        c.object.emplace_back(25 * u(rng), 25 * u(rng), 0);
    const cv::Vec3d w(0.9 * u(rng), 0.9 * u(rng), 3.1 * u(rng));
    cv::Rodrigues(w, c.pose.rotation);
    const double z = 230 + 170 * u(rng);
    c.pose.translation = {0.3 * z * u(rng), 0.2 * z * u(rng), z};
    return c;
}

pose::CameraIntrinsics camera(std::vector<double> distortion) {
    pose::CameraIntrinsics cam;
    cam.matrix = {910, 0, 641.3, 0, 905, 357.8, 0, 0, 1};
    cam.distortion = std::move(distortion);
    return cam;
}

// cv::projectPoints on the rotated points with a zero rotation vector: its columns 0-5 are the
// left perturbation's Jacobian.
pose::Projection openCv(const Case& c, const pose::CameraIntrinsics& cam) {
    std::vector<cv::Point3d> rotated;
    for (const auto& p : c.object) {
        const cv::Vec3d q = c.pose.rotation * cv::Vec3d(p.x, p.y, p.z);
        rotated.emplace_back(q[0], q[1], q[2]);
    }
    pose::Projection out;
    cv::Mat j;
    cv::projectPoints(rotated, cv::Vec3d(0, 0, 0), c.pose.translation, cam.matrix, cam.distortion, out.pixels, j);
    for (int i = 0; i < static_cast<int>(c.object.size()); ++i) {
        out.du.emplace_back(j.ptr<double>(2 * i));
        out.dv.emplace_back(j.ptr<double>(2 * i + 1));
    }
    return out;
}

void expectSame(const pose::Projection& got, const pose::Projection& want, double pixel_tol, double jac_rel_tol) {
    ASSERT_EQ(got.pixels.size(), want.pixels.size());
    ASSERT_EQ(got.du.size(), want.du.size());
    for (std::size_t i = 0; i < got.pixels.size(); ++i) {
        EXPECT_NEAR(got.pixels[i].x, want.pixels[i].x, pixel_tol) << i;
        EXPECT_NEAR(got.pixels[i].y, want.pixels[i].y, pixel_tol) << i;
        for (int k = 0; k < 6; ++k) {
            EXPECT_NEAR(got.du[i][k], want.du[i][k], jac_rel_tol * (1 + std::abs(want.du[i][k]))) << i << " u " << k;
            EXPECT_NEAR(got.dv[i][k], want.dv[i][k], jac_rel_tol * (1 + std::abs(want.dv[i][k]))) << i << " v " << k;
        }
    }
}

} // namespace

TEST(Projection, ClosedFormEqualsOpenCvForEveryShortDistortion) {
    std::mt19937 rng(7);
    const std::vector<std::vector<double>> distortions = {
        {}, {-0.21, 0.07, 0, 0}, {-0.31, 0.12, 0.0013, -0.0021, -0.035}, {0.08, -0.2, -0.002, 0.0017, 0.31, 0, 0, 0}};
    for (const auto& d : distortions) {
        const auto cam = camera(d);
        ASSERT_TRUE(pose::closedFormDistortion(cam));
        for (int k = 0; k < 50; ++k) {
            const Case c = randomCase(rng);
            pose::Projection got;
            pose::projectPose(c.object, cam, c.pose, true, got);
            SCOPED_TRACE(testing::Message() << "distortion of " << d.size() << ", case " << k);
            expectSame(got, openCv(c, cam), 1e-9, 1e-9);
        }
    }
}

TEST(Projection, JacobianMatchesFiniteDifferences) {
    std::mt19937 rng(11);
    const auto cam = camera({-0.31, 0.12, 0.0013, -0.0021, -0.035});
    for (int k = 0; k < 20; ++k) {
        const Case c = randomCase(rng);
        pose::Projection at;
        pose::projectPose(c.object, cam, c.pose, true, at);
        for (int p = 0; p < 6; ++p) {
            const double h = 1e-6;
            pose::RigidTransform plus = c.pose, minus = c.pose;
            cv::Vec3d dw(0, 0, 0);
            if (p < 3) {
                dw[p] = h;
                cv::Matx33d rp, rm;
                cv::Rodrigues(dw, rp);
                cv::Rodrigues(-dw, rm);
                plus.rotation = rp * c.pose.rotation;
                minus.rotation = rm * c.pose.rotation;
            } else {
                plus.translation[p - 3] += h;
                minus.translation[p - 3] -= h;
            }
            pose::Projection a, b;
            pose::projectPose(c.object, cam, plus, false, a);
            pose::projectPose(c.object, cam, minus, false, b);
            for (std::size_t i = 0; i < c.object.size(); ++i) {
                const double du = (a.pixels[i].x - b.pixels[i].x) / (2 * h);
                const double dv = (a.pixels[i].y - b.pixels[i].y) / (2 * h);
                EXPECT_NEAR(at.du[i][p], du, 1e-4 * (1 + std::abs(du))) << "case " << k << " point " << i << " p " << p;
                EXPECT_NEAR(at.dv[i][p], dv, 1e-4 * (1 + std::abs(dv))) << "case " << k << " point " << i << " p " << p;
            }
        }
    }
}

TEST(Projection, LongDistortionGoesThroughOpenCv) {
    std::mt19937 rng(13);
    // The rational model (k4-k6) and thin prism terms: outside the closed form.
    const auto cam = camera({-0.2, 0.05, 0.001, -0.001, 0.01, 0.02, -0.01, 0.003, 0.0004, 0, -0.0002, 0});
    EXPECT_FALSE(pose::closedFormDistortion(cam));
    for (int k = 0; k < 20; ++k) {
        const Case c = randomCase(rng);
        pose::Projection got;
        pose::projectPose(c.object, cam, c.pose, true, got);
        expectSame(got, openCv(c, cam), 1e-9, 1e-9);
        pose::Projection pixels_only;
        pose::projectPose(c.object, cam, c.pose, false, pixels_only);
        EXPECT_TRUE(pixels_only.du.empty());
        ASSERT_EQ(pixels_only.pixels.size(), got.pixels.size());
        EXPECT_EQ(pixels_only.pixels[3], got.pixels[3]);
    }
}

TEST(Projection, BuffersAreReusedAcrossSizes) {
    std::mt19937 rng(17);
    const auto cam = camera({});
    Case c = randomCase(rng);
    pose::Projection out;
    pose::projectPose(c.object, cam, c.pose, true, out);
    EXPECT_EQ(out.pixels.size(), 16U);
    c.object.resize(4);
    pose::projectPose(c.object, cam, c.pose, false, out);
    EXPECT_EQ(out.pixels.size(), 4U);
    EXPECT_TRUE(out.du.empty());
}
