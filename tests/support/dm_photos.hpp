// A synthetic set of hard photos of bare Data Matrix symbols, rendered here (core/sim's planar
// renderer) so that dm mode's generalisation is measured on images no one tuned to: square and
// rectangular symbols (ZXing's writer picks the shape) under steep perspective and lens
// distortion, modules of uneven width (per-column and per-row jitter, ink spread), low contrast
// under uneven light, and damage (scratches, blotches), each set with blur, noise and JPEG. And the
// peer: stock ZXing 1.4 on the whole image. Deterministic for a seed.
// Thread-safety: functions of their arguments; reentrant.
#pragma once

#include <ZXing/BitMatrix.h>
#include <ZXing/MultiFormatWriter.h>
#include <ZXing/ReadBarcode.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/sim/scene.hpp"

namespace fima::testing {

enum class DmHardness { Perspective, Uneven, LowContrast, Damage, Mixed };

inline const char* hardnessName(DmHardness h) {
    switch (h) {
    case DmHardness::Perspective:
        return "perspective+lens";
    case DmHardness::Uneven:
        return "uneven modules";
    case DmHardness::LowContrast:
        return "low contrast, uneven light";
    case DmHardness::Damage:
        return "damage";
    case DmHardness::Mixed:
        return "mixed";
    }
    return "?";
}

struct DmPhoto {
    cv::Mat image; // CV_8UC1, 640x480
    std::string text;
    DmHardness kind = DmHardness::Mixed;
    int rows = 0, cols = 0;
};

// Stock ZXing 1.4 on the whole image: DataMatrix only, try harder, try rotate. "" if nothing;
// the raw bytes into `bytes` where given.
inline std::string zxingStockRead(const cv::Mat& gray, std::string* bytes = nullptr) {
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setTryHarder(true);
    hints.setTryRotate(true);
    try {
        const auto r = ZXing::ReadBarcode(
            {gray.data, gray.cols, gray.rows, ZXing::ImageFormat::Lum, static_cast<int>(gray.step)}, hints);
        if (!r.isValid()) return {};
        if (bytes != nullptr) bytes->assign(r.bytes().begin(), r.bytes().end());
        return r.text();
    } catch (const std::exception&) { return {}; }
}

namespace dm_photos_detail {

inline cv::Matx33d rotation(double yaw_deg, double pitch_deg, double roll_deg) {
    cv::Matx33d x, y, z;
    cv::Rodrigues(cv::Vec3d(pitch_deg, 0, 0) * (CV_PI / 180), x);
    cv::Rodrigues(cv::Vec3d(0, yaw_deg, 0) * (CV_PI / 180), y);
    cv::Rodrigues(cv::Vec3d(0, 0, roll_deg) * (CV_PI / 180), z);
    return x * y * z;
}

// Module edges along one axis: `n` modules of nominal `px`, each width scaled by 1 +- `jitter`
// (uniform), rescaled to the nominal total.
inline std::vector<double> moduleEdges(int n, double px, double jitter, std::mt19937& rng) {
    std::uniform_real_distribution<double> u(-jitter, jitter);
    std::vector<double> w(static_cast<std::size_t>(n));
    double sum = 0;
    for (auto& v : w) {
        v = 1 + u(rng);
        sum += v;
    }
    std::vector<double> edges{0};
    for (const double v : w)
        edges.push_back(edges.back() + v * px * n / sum);
    return edges;
}

} // namespace dm_photos_detail

// `per_kind` photos of each hardness, seeded by `seed`.
inline std::vector<DmPhoto> renderDmPhotos(int per_kind, std::uint32_t seed) {
    using namespace dm_photos_detail;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u01(0, 1);
    auto uni = [&](double a, double b) { return a + (b - a) * u01(rng); };
    const std::string alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-abcdefghijklmnopqrstuvwxyz./";
    sim::CameraModel cam;
    cam.width = 640;
    cam.height = 480;
    cam.fx = cam.fy = 560;
    cam.cx = 319.5;
    cam.cy = 239.5;
    std::vector<DmPhoto> out;
    const std::array kinds{DmHardness::Perspective, DmHardness::Uneven, DmHardness::LowContrast, DmHardness::Damage,
                           DmHardness::Mixed};
    for (int i = 0; i < per_kind; ++i) {
        for (const DmHardness kind : kinds) {
            DmPhoto photo;
            photo.kind = kind;
            const int length = 3 + static_cast<int>(u01(rng) * 28);
            for (int k = 0; k < length; ++k)
                photo.text += alphabet[static_cast<std::size_t>(u01(rng) * static_cast<double>(alphabet.size()))];
            const ZXing::BitMatrix bits =
                ZXing::MultiFormatWriter(ZXing::BarcodeFormat::DataMatrix).setMargin(0).encode(photo.text, 1, 1);
            photo.rows = bits.height();
            photo.cols = bits.width();
            const bool perspective = kind == DmHardness::Perspective || kind == DmHardness::Mixed;
            const bool uneven = kind == DmHardness::Uneven || kind == DmHardness::Mixed;
            const bool low = kind == DmHardness::LowContrast || kind == DmHardness::Mixed;
            const bool damage = kind == DmHardness::Damage || kind == DmHardness::Mixed;
            // The print: 12 px a module, a quiet zone of 2-4 modules, modules of uneven width.
            const double px = 12;
            const int quiet = 2 + static_cast<int>(u01(rng) * 3);
            const double jitter = uneven ? uni(0.2, 0.35) : uni(0, 0.06);
            const auto xs = moduleEdges(photo.cols, px, jitter, rng), ys = moduleEdges(photo.rows, px, jitter, rng);
            const int qpx = static_cast<int>(quiet * px);
            cv::Mat tex(static_cast<int>(std::lround(ys.back())) + 2 * qpx,
                        static_cast<int>(std::lround(xs.back())) + 2 * qpx, CV_8UC1, cv::Scalar(255));
            for (int r = 0; r < photo.rows; ++r) {
                for (int c = 0; c < photo.cols; ++c) {
                    if (!bits.get(c, r)) continue;
                    const auto cs = static_cast<std::size_t>(c), rs = static_cast<std::size_t>(r);
                    const cv::Point a(qpx + static_cast<int>(std::lround(xs[cs])),
                                      qpx + static_cast<int>(std::lround(ys[rs])));
                    const cv::Point b(qpx + static_cast<int>(std::lround(xs[cs + 1])),
                                      qpx + static_cast<int>(std::lround(ys[rs + 1])));
                    cv::rectangle(tex, cv::Rect(a, b), cv::Scalar(0), cv::FILLED);
                }
            }
            if (uneven) { // ink spread or thinning by up to a fifth of a module
                const int k = 1 + static_cast<int>(u01(rng) * 2);
                const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * k + 1, 2 * k + 1});
                if (u01(rng) < 0.5) {
                    cv::erode(tex, tex, kernel);
                } else {
                    cv::dilate(tex, tex, kernel);
                }
            }
            if (damage) { // scratches across the symbol and a blotch or two
                const cv::Point2d lo(qpx, qpx), size(xs.back(), ys.back());
                const int scratches = 1 + static_cast<int>(u01(rng) * 2);
                for (int s = 0; s < scratches; ++s) {
                    const cv::Point2d p(lo.x + uni(0.1, 0.9) * size.x, lo.y + uni(0.1, 0.9) * size.y);
                    const double angle = uni(0, CV_PI), len = uni(0.3, 0.8) * size.x;
                    const cv::Point2d d(std::cos(angle) * len / 2, std::sin(angle) * len / 2);
                    cv::line(tex, p - d, p + d, cv::Scalar(u01(rng) < 0.7 ? 255 : 0),
                             static_cast<int>(uni(0.25, 0.6) * px), cv::LINE_AA);
                }
                if (u01(rng) < 0.6) {
                    const cv::Point2d p(lo.x + uni(0.2, 0.8) * size.x, lo.y + uni(0.2, 0.8) * size.y);
                    cv::circle(tex, p, static_cast<int>(uni(0.6, 1.4) * px), cv::Scalar(u01(rng) < 0.5 ? 255 : 0),
                               cv::FILLED, cv::LINE_AA);
                }
            }
            // Seen by the camera: module size 2.5-6 px in the image, anywhere in the view.
            const double px_per_mm = px; // 1 mm modules
            const sim::PlanarTexture texture{tex, px_per_mm, {0, 0}};
            const double w_mm = tex.cols / px_per_mm, h_mm = tex.rows / px_per_mm;
            sim::CameraModel c = cam;
            if (perspective) c.k1 = uni(-0.3, 0.05);
            const double max_tilt = perspective ? 60 : 25;
            bool rendered = false;
            for (int attempt = 0; attempt < 50 && !rendered; ++attempt) {
                const double module_px = perspective ? uni(3.5, 7) : uni(2.8, 6);
                const double z = cam.fx / module_px;
                const double u = cam.width * uni(0.3, 0.7), v = cam.height * uni(0.3, 0.7);
                sim::Pose pose;
                pose.rotation = rotation(uni(-max_tilt, max_tilt), uni(-max_tilt, max_tilt) * 0.8, uni(0, 360));
                const cv::Vec3d centre((u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z);
                pose.translation = centre - pose.rotation * cv::Vec3d(w_mm / 2, h_mm / 2, 0);
                bool inside = true;
                for (const auto& [x, y] :
                     std::array<std::array<double, 2>, 4>{{{0, 0}, {w_mm, 0}, {w_mm, h_mm}, {0, h_mm}}}) {
                    const cv::Point2d p = sim::projectPoint(c, pose, {x, y});
                    inside = inside && p.x > 8 && p.y > 8 && p.x < cam.width - 8 && p.y < cam.height - 8;
                }
                if (!inside) continue;
                sim::ImagingOptions o;
                o.supersample = 2;
                o.paper_reflectance = uni(0.75, 0.9);
                o.ink_reflectance = low ? uni(0.4, 0.6) : uni(0.04, 0.15);
                o.background_reflectance = uni(0.2, 0.7);
                o.exposure = low ? uni(150, 255) : uni(200, 255);
                o.falloff = low ? uni(0.3, 0.7) : uni(0, 0.3);
                o.light_gradient = low ? uni(-0.5, 0.5) : uni(-0.15, 0.15);
                o.blur_sigma_px = uni(0.5, 1.2);
                o.noise_sigma = low ? uni(2, 4) : uni(1.5, 3);
                o.seed = static_cast<std::uint32_t>(rng());
                auto image = sim::renderPlanar(texture, c, pose, o);
                if (!image) continue;
                // A camera's JPEG.
                std::vector<std::uint8_t> jpeg;
                cv::imencode(".jpg", *image, jpeg,
                             {cv::IMWRITE_JPEG_QUALITY, static_cast<int>(uni(low ? 45 : 60, 90))});
                photo.image = cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
                rendered = true;
            }
            if (rendered) out.push_back(std::move(photo));
        }
    }
    return out;
}

} // namespace fima::testing
