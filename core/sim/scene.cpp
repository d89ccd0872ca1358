#include "core/sim/scene.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/marker/marker_render.hpp"

namespace fima::sim {
namespace {

cv::Matx33d rotX(double deg) {
    const double a = deg * CV_PI / 180, c = std::cos(a), s = std::sin(a);
    return {1, 0, 0, 0, c, -s, 0, s, c};
}
cv::Matx33d rotY(double deg) {
    const double a = deg * CV_PI / 180, c = std::cos(a), s = std::sin(a);
    return {c, 0, s, 0, 1, 0, -s, 0, c};
}
cv::Matx33d rotZ(double deg) {
    const double a = deg * CV_PI / 180, c = std::cos(a), s = std::sin(a);
    return {c, -s, 0, s, c, 0, 0, 0, 1};
}

// Homography from the marker plane (world mm, z = 0) to image pixels.
cv::Matx33d planeToImage(const CameraModel& camera, const Pose& pose) {
    const cv::Matx33d& r = pose.rotation;
    const cv::Matx33d rt(r(0, 0), r(0, 1), pose.translation[0], r(1, 0), r(1, 1), pose.translation[1], r(2, 0), r(2, 1),
                         pose.translation[2]);
    return camera.matrix() * rt;
}

void drawBackground(cv::Mat& bg, Background kind, double level, int ss, cv::RNG& rng) {
    bg.setTo(level);
    const int w = bg.cols, h = bg.rows;
    switch (kind) {
    case Background::Plain:
        break;
    case Background::Cage: {
        const int spacing = 46 * ss, thick = std::max(1, 3 * ss);
        const int ox = rng.uniform(0, spacing), oy = rng.uniform(0, spacing);
        for (int x = ox; x < w; x += spacing)
            cv::line(bg, {x, 0}, {x, h}, cv::Scalar(0.12), thick);
        for (int y = oy; y < h; y += spacing)
            cv::line(bg, {0, y}, {w, y}, cv::Scalar(0.12), thick);
        break;
    }
    case Background::Lines: {
        const double angle = rng.uniform(0.0, CV_PI);
        const double spacing = 14.0 * ss;
        const cv::Point2d dir(std::cos(angle), std::sin(angle)), normal(-dir.y, dir.x);
        const double span = std::hypot(w, h);
        const int lines = static_cast<int>(2 * span / spacing);
        for (int k = 0; k <= lines; ++k) {
            const cv::Point2d c = cv::Point2d(w / 2.0, h / 2.0) + normal * (-span + k * spacing);
            cv::line(bg, c - dir * span, c + dir * span, cv::Scalar(0.15), std::max(1, 2 * ss));
        }
        break;
    }
    case Background::Clutter: {
        for (int i = 0; i < 60; ++i) {
            const cv::Scalar v(rng.uniform(0.05, 0.95));
            const cv::Point a(rng.uniform(0, w), rng.uniform(0, h));
            switch (i % 4) {
            case 0:
                cv::rectangle(bg, a, a + cv::Point(rng.uniform(20, 200) * ss, rng.uniform(20, 200) * ss), v, -1);
                break;
            case 1:
                cv::circle(bg, a, rng.uniform(8, 80) * ss, v, -1);
                break;
            case 2:
                cv::line(bg, a, {rng.uniform(0, w), rng.uniform(0, h)}, v, rng.uniform(1, 6) * ss);
                break;
            default:
                cv::putText(bg, "FIMA 1234 STATION", a, cv::FONT_HERSHEY_SIMPLEX, 0.6 * ss, v, 2 * ss);
                break;
            }
        }
        break;
    }
    }
}

// Normalised image coordinates through the lens distortion (OpenCV's model).
cv::Point2d distortNormalized(const CameraModel& c, double x, double y) {
    const double r2 = x * x + y * y;
    const double radial = 1 + r2 * (c.k1 + r2 * (c.k2 + r2 * c.k3));
    return {x * radial + 2 * c.p1 * x * y + c.p2 * (r2 + 2 * x * x),
            y * radial + c.p1 * (r2 + 2 * y * y) + 2 * c.p2 * x * y};
}

// The normalised radius up to which the lens model is trusted: half as far again as the image's
// farthest corner (validateCamera checks the radial model is monotonic up to it).
double trustedRadius(const CameraModel& c) {
    const double dx = std::max(c.cx, c.width - 1 - c.cx) / c.fx;
    const double dy = std::max(c.cy, c.height - 1 - c.cy) / c.fy;
    return 1.5 * std::hypot(dx, dy);
}

// A camera-frame point (z > 0) in image pixels.
cv::Point2d projectCameraPoint(const CameraModel& camera, const cv::Vec3d& c) {
    if (!camera.hasDistortion()) return {camera.fx * c[0] / c[2] + camera.cx, camera.fy * c[1] / c[2] + camera.cy};
    const cv::Point2d d = distortNormalized(camera, c[0] / c[2], c[1] / c[2]);
    return {camera.fx * d.x + camera.cx, camera.fy * d.y + camera.cy};
}

// The image region (padded, clipped) that the plane polygon `outline` (plane mm, in front of the
// camera) covers. Through a lens its edges bow, so they are sampled; a polygon reaching past the
// trusted radius gets the whole image.
cv::Rect coveredRoi(const CameraModel& camera, const Pose& pose, const std::vector<cv::Point2d>& outline) {
    const cv::Rect image(0, 0, camera.width, camera.height);
    const int steps = camera.hasDistortion() ? 32 : 1;
    const double limit = trustedRadius(camera);
    std::vector<cv::Point2f> projected;
    for (std::size_t k = 0; k < outline.size(); ++k) {
        const cv::Point2d a = outline[k], b = outline[(k + 1) % outline.size()];
        for (int s = 0; s < steps; ++s) {
            const cv::Point2d p = a + (b - a) * (static_cast<double>(s) / steps);
            const cv::Vec3d c = pose.rotation * cv::Vec3d(p.x, p.y, 0) + pose.translation;
            if (camera.hasDistortion() && std::hypot(c[0] / c[2], c[1] / c[2]) > limit) return image;
            projected.emplace_back(projectCameraPoint(camera, c));
        }
    }
    const cv::Rect2d box = cv::boundingRect(projected);
    return cv::Rect(cvFloor(box.x) - 4, cvFloor(box.y) - 4, cvCeil(box.width) + 9, cvCeil(box.height) + 9) & image;
}

// Where each pixel of the supersampled `roi` sees the texture, in texture pixels: the inverse of
// texture -> ideal image (`texture_to_image`) -> lens distortion. The undistortion is OpenCV's
// iterative one on the 1x pixel grid; its small, smooth displacement is interpolated to the
// supersampled grid. Rays that meet the plane behind the camera map outside the texture.
cv::Mat lensTextureMap(const cv::Matx33d& texture_to_image, const CameraModel& camera, const cv::Rect& roi, int ss) {
    std::vector<cv::Point2f> grid;
    grid.reserve(static_cast<std::size_t>(roi.area()));
    for (int y = 0; y < roi.height; ++y) {
        for (int x = 0; x < roi.width; ++x)
            grid.emplace_back(static_cast<float>(roi.x + x), static_cast<float>(roi.y + y));
    }
    std::vector<cv::Point2f> ideal;
    cv::undistortPoints(grid, ideal, camera.matrix(), camera.distortion(), cv::noArray(), camera.matrix(),
                        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 20, 1e-9));
    for (std::size_t i = 0; i < grid.size(); ++i)
        ideal[i] -= grid[i];
    // cv::resize by a whole factor puts supersampled pixel j at 1x pixel (j - (ss - 1) / 2) / ss,
    // exactly the supersampling convention used here.
    cv::Mat displacement;
    cv::resize(cv::Mat(ideal).reshape(2, roi.height), displacement, {roi.width * ss, roi.height * ss}, 0, 0,
               cv::INTER_LINEAR);
    const cv::Matx33d inv = texture_to_image.inv();
    const double o = (ss - 1) / 2.0;
    for (int i = 0; i < displacement.rows; ++i) {
        auto* row = displacement.ptr<cv::Vec2f>(i);
        for (int j = 0; j < displacement.cols; ++j) {
            const double x = roi.x + (j - o) / ss + row[j][0], y = roi.y + (i - o) / ss + row[j][1];
            const double w = inv(2, 0) * x + inv(2, 1) * y + inv(2, 2);
            if (w <= 0) {
                row[j] = cv::Vec2f(-1e6F, -1e6F);
                continue;
            }
            row[j] = cv::Vec2f(static_cast<float>((inv(0, 0) * x + inv(0, 1) * y + inv(0, 2)) / w),
                               static_cast<float>((inv(1, 0) * x + inv(1, 1) * y + inv(1, 2)) / w));
        }
    }
    return displacement;
}

// Paints `texture` (CV_32F reflectance) seen through `texture_to_image` (texture px -> ideal
// image px) and the lens over `background`, the supersampled `roi` of the frame.
cv::Mat composite(const cv::Mat& background, const cv::Mat& texture, const cv::Matx33d& texture_to_image,
                  const CameraModel& camera, const cv::Rect& roi, int ss) {
    const cv::Size super_size(roi.width * ss, roi.height * ss);
    const cv::Mat ones(texture.size(), CV_32F, cv::Scalar(1));
    cv::Mat warped, mask;
    if (camera.hasDistortion()) {
        const cv::Mat map = lensTextureMap(texture_to_image, camera, roi, ss);
        cv::remap(texture, warped, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
        cv::remap(ones, mask, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
    } else {
        const double o = (ss - 1) / 2.0;
        const cv::Matx33d to_super(ss, 0, o - ss * roi.x, 0, ss, o - ss * roi.y, 0, 0, 1);
        const cv::Mat h(to_super * texture_to_image);
        cv::warpPerspective(texture, warped, h, super_size, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
        cv::warpPerspective(ones, mask, h, super_size, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
    }
    return background.mul(1.0 - mask) + warped;
}

// Distance (mm) from the camera to what the pixel (x, y) sees through the pinhole: the marker's
// card (half side `half_card_mm`, at `pose`) or the wall `wall_mm` ahead of the camera.
class RangeModel {
  public:
    RangeModel(const CameraModel& camera, const Pose& pose, double half_card_mm, double wall_mm)
        : n_(pose.rotation(0, 2), pose.rotation(1, 2), pose.rotation(2, 2)), nt_(n_.dot(pose.translation)),
          rt_(pose.rotation.t()), t_(pose.translation), half_card_(half_card_mm), wall_(wall_mm) {
        // Only rays through the card's pinhole image (its corners' bounding box, padded) can meet
        // the card: the others see the wall, and skip the intersection.
        double x0 = camera.width, y0 = camera.height, x1 = -1, y1 = -1;
        for (const double sx : {-1.0, 1.0}) {
            for (const double sy : {-1.0, 1.0}) {
                const cv::Vec3d c = pose.rotation * cv::Vec3d(sx * half_card_mm, sy * half_card_mm, 0) + t_;
                const double u = camera.fx * c[0] / c[2] + camera.cx, v = camera.fy * c[1] / c[2] + camera.cy;
                x0 = std::min(x0, u);
                x1 = std::max(x1, u);
                y0 = std::min(y0, v);
                y1 = std::max(y1, v);
            }
        }
        card_ = cv::Rect(cvFloor(x0) - 2, cvFloor(y0) - 2, cvCeil(x1 - x0) + 5, cvCeil(y1 - y0) + 5) &
                cv::Rect(0, 0, camera.width, camera.height);
    }
    // `ux`, `uy`: the pixel's normalised coordinates (x - cx) / fx, (y - cy) / fy.
    [[nodiscard]] float at(int x, int y, double ux, double uy) const {
        const cv::Vec3d ray(ux, uy, 1.0);
        const double length = cv::norm(ray);
        double r = wall_ * length;
        if (!card_.contains({x, y})) return static_cast<float>(r);
        const double denom = n_.dot(ray);
        if (std::abs(denom) > 1e-9 && nt_ / denom > 0) {
            const double t = nt_ / denom;
            const cv::Vec3d p = rt_ * (ray * t - t_);
            if (std::abs(p[0]) <= half_card_ && std::abs(p[1]) <= half_card_ && t * length < r) r = t * length;
        }
        return static_cast<float>(r);
    }

  private:
    cv::Vec3d n_;
    double nt_;
    cv::Matx33d rt_;
    cv::Vec3d t_;
    double half_card_, wall_;
    cv::Rect card_;
};

// Light (fill light with its inverse-square fall-off where `range` is given, beam fall-off,
// uneven slope, room light, vignetting), motion blur, defocus, sensor noise (shot and read) and
// gamma on the 1x reflectance frame, then 8-bit grey.
cv::Mat expose(cv::Mat frame, const CameraModel& camera, const ImagingOptions& opt, cv::RNG& rng,
               const RangeModel* range = nullptr) {
    // The light's gain, pixel by pixel, in one pass over the frame; the terms that depend on one
    // coordinate only are computed once per row or column.
    const double rmax2 = (camera.width / 2.0) * (camera.width / 2.0) + (camera.height / 2.0) * (camera.height / 2.0);
    const bool inverse_square = opt.fill_reference_mm > 0 && range != nullptr;
    std::vector<double> dx2(static_cast<std::size_t>(frame.cols)), slope(dx2.size()), ux(dx2.size());
    for (int x = 0; x < frame.cols; ++x) {
        const double dx = x - camera.width / 2.0;
        dx2[static_cast<std::size_t>(x)] = dx * dx;
        slope[static_cast<std::size_t>(x)] = 1.0 + opt.light_gradient * (2.0 * x / camera.width - 1.0);
        ux[static_cast<std::size_t>(x)] = (x - camera.cx) / camera.fx;
    }
    for (int y = 0; y < frame.rows; ++y) {
        auto* row = frame.ptr<float>(y);
        const double dy = y - camera.height / 2.0, dy2 = dy * dy;
        const double uy = (y - camera.cy) / camera.fy, uy2 = uy * uy;
        for (int x = 0; x < frame.cols; ++x) {
            const auto i = static_cast<std::size_t>(x);
            const double radial = 1.0 - opt.falloff * (dx2[i] + dy2) / rmax2;
            double fill = radial * slope[i] * opt.fill_share;
            if (inverse_square) fill *= std::pow(opt.fill_reference_mm / range->at(x, y, ux[i], uy), 2);
            double light = fill + opt.ambient;
            if (opt.vignetting > 0) {
                const double cos2 = 1.0 / (1.0 + ux[i] * ux[i] + uy2);
                light *= 1.0 - opt.vignetting + opt.vignetting * cos2 * cos2;
            }
            row[x] *= static_cast<float>(opt.exposure * light);
        }
    }
    if (opt.motion_blur_px >= 1.0) {
        const int k = 2 * static_cast<int>(std::ceil(opt.motion_blur_px / 2)) + 1;
        cv::Mat kernel = cv::Mat::zeros(k, k, CV_32F);
        // The segment, sampled densely and splatted bilinearly, centred on the anchor.
        const double a = opt.motion_blur_deg * CV_PI / 180, h = opt.motion_blur_px / 2;
        const int samples = 8 * k, centre = k / 2;
        for (int i = 0; i < samples; ++i) {
            const double s = h * (2.0 * i / (samples - 1) - 1.0);
            const double px = centre + s * std::cos(a), py = centre + s * std::sin(a);
            const int x0 = std::clamp(static_cast<int>(std::floor(px)), 0, k - 2);
            const int y0 = std::clamp(static_cast<int>(std::floor(py)), 0, k - 2);
            const double fx = std::clamp(px - x0, 0.0, 1.0), fy = std::clamp(py - y0, 0.0, 1.0);
            kernel.at<float>(y0, x0) += static_cast<float>((1 - fx) * (1 - fy));
            kernel.at<float>(y0, x0 + 1) += static_cast<float>(fx * (1 - fy));
            kernel.at<float>(y0 + 1, x0) += static_cast<float>((1 - fx) * fy);
            kernel.at<float>(y0 + 1, x0 + 1) += static_cast<float>(fx * fy);
        }
        kernel /= cv::sum(kernel)[0];
        cv::filter2D(frame, frame, -1, kernel, {-1, -1}, 0, cv::BORDER_REFLECT);
    }
    if (opt.blur_sigma_px > 0) cv::GaussianBlur(frame, frame, {0, 0}, opt.blur_sigma_px);
    if (opt.shot_noise > 0) {
        cv::Mat shot(frame.size(), CV_32F), sd;
        rng.fill(shot, cv::RNG::NORMAL, 0, 1);
        cv::sqrt(cv::max(frame, 0.0) * opt.shot_noise, sd);
        frame += shot.mul(sd);
    }
    if (opt.noise_sigma > 0) {
        cv::Mat noise(frame.size(), CV_32F);
        rng.fill(noise, cv::RNG::NORMAL, 0, opt.noise_sigma);
        frame += noise;
    }
    if (opt.gamma != 1.0 && opt.gamma > 0) {
        frame = cv::max(frame, 0.0) / 255.0;
        cv::pow(frame, 1.0 / opt.gamma, frame);
        frame *= 255.0;
    }
    cv::Mat out;
    frame.convertTo(out, CV_8U);
    return out;
}

} // namespace

const ImageQuad* Scene::quad(const std::string& name) const {
    for (const auto& q : truth) {
        if (q.name == name) return &q;
    }
    return nullptr;
}

Pose facingPose(double distance_mm, double yaw_deg, double pitch_deg, double roll_deg, cv::Vec2d offset_mm) {
    // Facing the camera: marker x = camera x, marker y = -camera y, marker z = -camera z.
    const cv::Matx33d facing(1, 0, 0, 0, -1, 0, 0, 0, -1);
    Pose p;
    p.rotation = facing * rotY(yaw_deg) * rotX(pitch_deg) * rotZ(roll_deg);
    p.translation = {offset_mm[0], offset_mm[1], distance_mm};
    return p;
}

Status validateCamera(const CameraModel& c) {
    constexpr int kMaxSide = 16384;
    if (c.width < 1 || c.height < 1 || c.width > kMaxSide || c.height > kMaxSide) {
        return invalidArgument("camera image size " + std::to_string(c.width) + "x" + std::to_string(c.height) +
                               " is out of range (1.." + std::to_string(kMaxSide) + ")");
    }
    for (double v : {c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2, c.k3}) {
        if (!std::isfinite(v)) return invalidArgument("camera parameters must be finite");
    }
    if (c.fx <= 0 || c.fy <= 0) return invalidArgument("camera focal lengths must be positive");
    // r * (1 + k1 r^2 + k2 r^4 + k3 r^6) must grow with r over the view, or the lens is not invertible.
    const double limit = trustedRadius(c);
    for (int i = 1; i <= 200; ++i) {
        const double r2 = std::pow(limit * i / 200, 2);
        if (1 + r2 * (3 * c.k1 + r2 * (5 * c.k2 + r2 * 7 * c.k3)) <= 0) {
            return invalidArgument("lens distortion too strong: its radial model folds over within the view");
        }
    }
    return Done{};
}

cv::Point2d projectPoint(const CameraModel& camera, const Pose& pose, marker::WorldPoint p) {
    return projectCameraPoint(camera, pose.rotation * cv::Vec3d(p.x, p.y, 0) + pose.translation);
}

Expected<Scene> renderScene(const marker::Marker& marker, const CameraModel& camera, const Pose& pose,
                            const SceneOptions& opt) {
    if (auto valid = validateCamera(camera); !valid) return valid.error();
    const int ss = std::clamp(opt.supersample, 1, 8);
    const double half_card = marker.pageSideMm() / 2 + opt.card_margin_mm;
    Scene scene;
    // The card's corners must be in front of the camera and the pattern inside the image.
    double max_px_per_mm = 0;
    std::vector<cv::Point2d> card;
    for (const auto& c : {cv::Point2d{-half_card, half_card}, cv::Point2d{half_card, half_card},
                          cv::Point2d{half_card, -half_card}, cv::Point2d{-half_card, -half_card}}) {
        const cv::Vec3d cam = pose.rotation * cv::Vec3d(c.x, c.y, 0) + pose.translation;
        if (cam[2] <= 1.0) return invalidArgument("the marker is behind the camera");
        card.push_back(c);
        max_px_per_mm = std::max(max_px_per_mm, camera.fx / cam[2]);
    }
    for (const auto& q : marker.quads) {
        ImageQuad iq{q.name, {}};
        for (std::size_t k = 0; k < 4; ++k) {
            iq.corners[k] = projectPoint(camera, pose, q.corners[k]);
            const auto& p = iq.corners[k];
            if (q.name == "pattern" && (p.x < 0 || p.y < 0 || p.x > camera.width - 1 || p.y > camera.height - 1)) {
                return invalidArgument("the pattern is not wholly inside the image");
            }
        }
        scene.truth.push_back(iq);
    }

    // The print as reflectance, at a resolution no coarser than the supersampled view.
    const double module = marker.dm_module_mm > 0 ? marker.dm_module_mm : marker.aruco_module_mm;
    const double dpi = std::clamp(std::max(max_px_per_mm * ss * 25.4, 2.5 / module * 25.4), 50.0, 2400.0);
    auto raster = marker::rasterize(marker, dpi);
    if (!raster) return raster.error();
    const marker::RasterGeometry g = marker::rasterGeometry(marker, dpi);
    const int pad = static_cast<int>(std::lround(opt.card_margin_mm * g.px_per_mm));
    cv::Mat print;
    cv::copyMakeBorder(*raster, print, pad, pad, pad, pad, cv::BORDER_CONSTANT, cv::Scalar(255));
    print.convertTo(print, CV_32F, (opt.paper_reflectance - opt.ink_reflectance) / 255.0, opt.ink_reflectance);

    // The background over the whole frame at 1x; the card's neighbourhood (the region of
    // interest) re-rendered at `ss` x and composited there.
    cv::RNG rng(opt.seed);
    cv::Mat frame(camera.height, camera.width, CV_32F);
    drawBackground(frame, opt.background, opt.background_reflectance, 1, rng);
    const cv::Rect roi = coveredRoi(camera, pose, card);

    // Raster pixel -> page mm -> world mm -> image px.
    const double page_origin = marker.pageSideMm() / 2; // world (0,0) in page mm
    const double inv = 1.0 / g.px_per_mm;
    const cv::Matx33d raster_to_page(inv, 0, (0.5 - pad) * inv, 0, inv, (0.5 - pad) * inv, 0, 0, 1);
    const cv::Matx33d page_to_world(1, 0, -page_origin, 0, -1, page_origin, 0, 0, 1);
    const cv::Size super_size(roi.width * ss, roi.height * ss);
    cv::Mat bg;
    cv::resize(frame(roi), bg, super_size, 0, 0, cv::INTER_LINEAR);
    cv::Mat view = opt.draw_marker ? composite(bg, print, planeToImage(camera, pose) * page_to_world * raster_to_page,
                                               camera, roi, ss)
                                   : bg;

    // Occluders: circles whose centres fall inside the pattern.
    if (opt.occluding_circles > 0 && opt.draw_marker) {
        // The marker's side in the image: the DAH's pattern quad, or the square of its outer edge.
        const double s2 = marker.request.size_mm / 2;
        std::array<cv::Point2d, 4> outer;
        if (const ImageQuad* pattern = scene.quad("pattern")) {
            outer = pattern->corners;
        } else {
            outer = {projectPoint(camera, pose, {-s2, s2}), projectPoint(camera, pose, {s2, s2}),
                     projectPoint(camera, pose, {s2, -s2}), projectPoint(camera, pose, {-s2, -s2})};
        }
        const double side = (cv::norm(outer[0] - outer[1]) + cv::norm(outer[1] - outer[2])) / 2;
        cv::RNG own_rng(opt.occluder_seed);
        cv::RNG& orng = opt.occluder_seed != 0 ? own_rng : rng;
        for (int i = 0; i < opt.occluding_circles; ++i) {
            const marker::WorldPoint wp{orng.uniform(-s2, s2), orng.uniform(-s2, s2)};
            Occluder occ;
            occ.centre = projectPoint(camera, pose, wp);
            occ.radius = side * orng.uniform(opt.occluder_min_radius, opt.occluder_max_radius);
            const double refl = orng.uniform(0, 2) == 0 ? orng.uniform(0.02, 0.3) : orng.uniform(0.55, 0.95);
            occ.level = refl * opt.exposure;
            const cv::Point centre(cvRound(ss * (occ.centre.x - roi.x + 0.5) - 0.5),
                                   cvRound(ss * (occ.centre.y - roi.y + 0.5) - 0.5));
            cv::circle(view, centre, cvRound(occ.radius * ss), cv::Scalar(refl), -1, cv::LINE_AA);
            scene.occluders.push_back(occ);
        }
    }
    if (opt.draw_marker) {
        for (const auto& name : opt.covered_quads) {
            const marker::NamedQuad* q = marker.quad(name);
            if (!q) continue;
            const double cx = (q->corners[0].x + q->corners[2].x) / 2, cy = (q->corners[0].y + q->corners[2].y) / 2;
            const double grow = 1 + 2 * opt.cover_margin;
            std::array<cv::Point, 4> poly;
            constexpr int kShift = 4; // sub-pixel vertices, 1/16 px
            for (std::size_t k = 0; k < 4; ++k) {
                const marker::WorldPoint wp{cx + (q->corners[k].x - cx) * grow, cy + (q->corners[k].y - cy) * grow};
                const cv::Point2d px = projectPoint(camera, pose, wp);
                poly[k] = {cvRound((ss * (px.x - roi.x + 0.5) - 0.5) * (1 << kShift)),
                           cvRound((ss * (px.y - roi.y + 0.5) - 0.5) * (1 << kShift))};
            }
            cv::fillConvexPoly(view, poly.data(), 4, cv::Scalar(opt.cover_reflectance), cv::LINE_AA, kShift);
        }
    }
    cv::Mat small;
    cv::resize(view, small, roi.size(), 0, 0, cv::INTER_AREA);
    small.copyTo(frame(roi));
    const double wall = opt.background_range_mm > 0 ? opt.background_range_mm : 3 * pose.translation[2];
    const RangeModel range(camera, pose, half_card, wall);
    scene.image = expose(std::move(frame), camera, opt, rng, &range);
    return scene;
}

Expected<cv::Mat> renderPlanar(const PlanarTexture& texture, const CameraModel& camera, const Pose& pose,
                               const ImagingOptions& opt) {
    if (auto valid = validateCamera(camera); !valid) return valid.error();
    if (texture.image.empty() || texture.image.type() != CV_8UC1) {
        return invalidArgument("the texture must be a non-empty 8-bit grey image");
    }
    if (!(std::isfinite(texture.px_per_mm) && texture.px_per_mm > 0)) {
        return invalidArgument("the texture's scale must be positive");
    }
    const int ss = std::clamp(opt.supersample, 1, 8);
    const double w_mm = texture.image.cols / texture.px_per_mm, h_mm = texture.image.rows / texture.px_per_mm;
    const cv::Point2d o = texture.origin_mm;
    const std::vector<cv::Point2d> outline{o, o + cv::Point2d(w_mm, 0), o + cv::Point2d(w_mm, h_mm),
                                           o + cv::Point2d(0, h_mm)};
    double max_px_per_mm = 0;
    for (const auto& p : outline) {
        const cv::Vec3d cam = pose.rotation * cv::Vec3d(p.x, p.y, 0) + pose.translation;
        if (cam[2] <= 1.0) return invalidArgument("a corner of the texture is behind the camera");
        max_px_per_mm = std::max(max_px_per_mm, std::max(camera.fx, camera.fy) / cam[2]);
    }
    // A texture much finer than the supersampled view would alias: average it down first.
    cv::Mat tex = texture.image;
    double scale_x = texture.px_per_mm, scale_y = texture.px_per_mm; // texture px per mm, each axis
    const double target = max_px_per_mm * ss;
    if (texture.px_per_mm > 1.5 * target) {
        const cv::Size reduced(std::max(1, static_cast<int>(std::lround(tex.cols * target / texture.px_per_mm))),
                               std::max(1, static_cast<int>(std::lround(tex.rows * target / texture.px_per_mm))));
        cv::resize(texture.image, tex, reduced, 0, 0, cv::INTER_AREA);
        scale_x = reduced.width / w_mm;
        scale_y = reduced.height / h_mm;
    }
    tex.convertTo(tex, CV_32F, (opt.paper_reflectance - opt.ink_reflectance) / 255.0, opt.ink_reflectance);
    const cv::Matx33d texture_to_plane(1 / scale_x, 0, o.x + 0.5 / scale_x, 0, 1 / scale_y, o.y + 0.5 / scale_y, 0, 0,
                                       1);

    cv::RNG rng(opt.seed);
    cv::Mat frame(camera.height, camera.width, CV_32F);
    drawBackground(frame, opt.background, opt.background_reflectance, 1, rng);
    const cv::Rect roi = coveredRoi(camera, pose, outline);
    if (roi.area() > 0) {
        cv::Mat bg;
        cv::resize(frame(roi), bg, {roi.width * ss, roi.height * ss}, 0, 0, cv::INTER_LINEAR);
        const cv::Mat view = composite(bg, tex, planeToImage(camera, pose) * texture_to_plane, camera, roi, ss);
        cv::Mat small;
        cv::resize(view, small, roi.size(), 0, 0, cv::INTER_AREA);
        small.copyTo(frame(roi));
    }
    return expose(std::move(frame), camera, opt, rng);
}

} // namespace fima::sim
