// Binary test images for the stages that work on thresholds (contours, polygons): random noise,
// blurred noise, rectangles and rings, and the threshold of DAH patterns on synthetic frames.
#pragma once

#include <random>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"

namespace fima::testing {

// Binary test images: random noise at several densities, blurred noise (blobs with holes and
// thin bridges), random rectangles and rings (deep nesting), touching the image border.
inline std::vector<cv::Mat> binaryImages() {
    std::vector<cv::Mat> out;
    std::mt19937 rng(7);
    for (int k = 0; k < 24; ++k) {
        const int w = 8 + static_cast<int>(rng() % 120), h = 8 + static_cast<int>(rng() % 90);
        cv::Mat noise(h, w, CV_8UC1);
        cv::randu(noise, 0, 256);
        cv::Mat img;
        if (k % 3 == 0) {
            cv::threshold(noise, img, 255 * (0.3 + 0.05 * (k % 8)), 255, cv::THRESH_BINARY);
        } else if (k % 3 == 1) {
            cv::GaussianBlur(noise, img, {0, 0}, 1.0 + k % 4);
            cv::adaptiveThreshold(img, img, 255, cv::ADAPTIVE_THRESH_MEAN_C, cv::THRESH_BINARY, 7, 0);
        } else {
            img = cv::Mat::zeros(h, w, CV_8UC1);
            for (int r = 0; r < 12; ++r) {
                const cv::Point a(static_cast<int>(rng() % w), static_cast<int>(rng() % h));
                const cv::Point b(static_cast<int>(rng() % w), static_cast<int>(rng() % h));
                cv::rectangle(img, a, b, cv::Scalar(r % 2 == 0 ? 255 : 0), r % 3 == 0 ? -1 : 1 + r % 2);
                cv::circle(img, b, 2 + static_cast<int>(rng() % 12), cv::Scalar(r % 2 == 0 ? 0 : 200), 1 + r % 3);
            }
        }
        out.push_back(img);
    }
    // A DAH pattern's threshold on a synthetic frame (the detector's real input).
    marker::MarkerRequest r;
    r.payload = "DAH-pattern";
    const auto m = marker::buildMarker(r).value();
    const sim::CameraModel cam;
    for (int i = 0; i < 4; ++i) {
        sim::SceneOptions o;
        o.seed = static_cast<std::uint32_t>(40 + i);
        o.background = static_cast<sim::Background>(i % 4);
        o.noise_sigma = 4;
        auto scene = sim::renderScene(m, cam, sim::facingPose(150 + 30 * i, 10.0 * i, -5, 20.0 * i), o);
        if (!scene) continue;
        cv::Mat half, bin;
        cv::resize(scene->image, half, {}, 0.5, 0.5, cv::INTER_AREA);
        cv::adaptiveThreshold(half, bin, 255, cv::ADAPTIVE_THRESH_MEAN_C, cv::THRESH_BINARY_INV, 25, 7);
        out.push_back(bin);
    }
    return out;
}

} // namespace fima::testing
