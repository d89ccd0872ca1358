// fima-pose-bench: pose accuracy on rendered frames at known poses (not a timing benchmark).
// A 50 mm DAH pattern seen by a 1280x720 camera (f = 900 px) with blur and sensor noise:
//   - static views at 80-250 mm (the paper's docking range is 50-250 mm; nearer than ~80 mm the
//     pattern and its quiet zone no longer fit a 720 px frame at this focal length), at random
//     tilts up to 35 degrees, clean and with 10 occluders;
//   - a docking approach, 250 -> 80 mm, as a video sequence.
// For each: median and 95th-percentile errors of translation, lateral position and yaw, and the
// flip count, for DAH with every found corner (tracked on the sequence), DAH with the four outer
// corners only (the paper's choice), and a single ArUco (the pattern's top-right one) found by
// OpenCV's detectMarkers with subpixel refinement and posed by solvePnP IPPE_SQUARE; on the static
// views also the same detections cut down to what the dmbox read (one finder box) and the
// ids+registry read (the two ArUco markers) pose from.
// Then the time of a pose on the approach's own corners (one thread, medians of 7 passes): the
// tracked estimate the pipeline's ordered stage runs (IPPE, then LM from both branches and from the
// previous frame's pose), the cold one (no previous pose), and OpenCV's solvePnP IPPE followed by
// solvePnPRefineLM on the same points as the peer.
// Usage: fima_pose_bench [VIEWS_PER_DISTANCE [SEQUENCE_FRAMES]]   (defaults 40 and 1000)
#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <opencv2/aruco.hpp>
#include <opencv2/calib3d.hpp>

#include "core/detect/dah/dah_layout.hpp"
#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/tag36h10.hpp"
#include "core/pose/pattern_points.hpp"
#include "core/pose/pose.hpp"
#include "core/pose/pose_tracker.hpp"
#include "core/sim/scene.hpp"

using namespace fima;

namespace {

// The estimator's accuracy: every converged solution counts (the validity rule off, docs/pose.md
// §5 says which of these the reader reports valid). Its limits only say "valid" or not; they do
// not change a solution.
pose::PoseOptions accuracy() {
    pose::PoseOptions o;
    o.validity = pose::anySolvedPose();
    return o;
}
pose::TrackerOptions accuracyTracker() {
    pose::TrackerOptions t;
    t.pose = accuracy();
    return t;
}

constexpr double kSizeMm = 50;
constexpr double kDeg = 180.0 / CV_PI;

struct Errors {
    std::vector<double> translation, lateral, depth, yaw, rotation;
    int attempts = 0;
    int flips = 0;
    [[nodiscard]] int found() const { return static_cast<int>(translation.size()); }
};

// Errors as the AMR sees them: the camera's position in the pattern frame (lateral = along the
// pattern's x, depth = along its normal) and the rotation about the pattern's vertical axis.
void record(Errors& e, const pose::RigidTransform& est, const pose::RigidTransform& truth) {
    const cv::Vec3d cam_est = est.inverse().translation, cam_true = truth.inverse().translation;
    const cv::Vec3d d = cam_est - cam_true;
    e.translation.push_back(cv::norm(est.translation - truth.translation));
    e.lateral.push_back(std::abs(d[0]));
    e.depth.push_back(std::abs(d[2]));
    const cv::Matx33d rel = truth.rotation.t() * est.rotation; // in the pattern frame
    cv::Vec3d w;
    cv::Rodrigues(rel, w);
    e.yaw.push_back(std::abs(w[1]) * kDeg);
    e.rotation.push_back(cv::norm(w) * kDeg);
}

double percentile(std::vector<double> v, double p) {
    if (v.empty()) return NAN;
    std::sort(v.begin(), v.end());
    const auto k = static_cast<std::size_t>(std::lround(p * static_cast<double>(v.size() - 1)));
    return v[k];
}

// The single-ArUco baseline: OpenCV finds and refines the top-right ArUco; IPPE_SQUARE poses it;
// the pose is moved to the pattern's centre through the layout.
class ArucoBaseline {
  public:
    ArucoBaseline() : params_(cv::aruco::DetectorParameters::create()) {
        params_->cornerRefinementMethod = cv::aruco::CORNER_REFINE_SUBPIX;
        const auto cell = detect::dahCellCorners(detect::DahCell::TopRight);
        const double unit = kSizeMm / marker::dah::kGridUnits;
        side_ = (cell[1].x - cell[0].x) * unit;
        const cv::Point2f c = (cell[0] + cell[2]) * 0.5F;
        aruco_in_pattern_ = {cv::Matx33d::eye(), {c.x * unit, c.y * unit, 0}};
    }

    std::optional<pose::RigidTransform> estimate(const cv::Mat& gray, int id, const pose::CameraIntrinsics& cam) {
        std::vector<int> ids;
        std::vector<std::vector<cv::Point2f>> corners;
        cv::aruco::detectMarkers(gray, marker::tag36h10Dictionary(), corners, ids, params_);
        for (std::size_t i = 0; i < ids.size(); ++i) {
            if (ids[i] != id) continue;
            const double h = side_ / 2;
            const std::vector<cv::Point3d> obj = {{-h, h, 0}, {h, h, 0}, {h, -h, 0}, {-h, -h, 0}};
            cv::Vec3d rvec, tvec;
            if (!cv::solvePnP(obj, corners[i], cam.matrix, cam.distortion, rvec, tvec, false, cv::SOLVEPNP_IPPE_SQUARE))
                return std::nullopt;
            pose::RigidTransform cam_from_aruco;
            cv::Rodrigues(rvec, cam_from_aruco.rotation);
            cam_from_aruco.translation = tvec;
            return cam_from_aruco * aruco_in_pattern_.inverse();
        }
        return std::nullopt;
    }

  private:
    cv::Ptr<cv::aruco::DetectorParameters> params_;
    double side_ = 0;
    pose::RigidTransform aruco_in_pattern_; // aruco frame -> pattern frame
};

struct Methods {
    Errors all, outer, aruco, box, ids;
};

// The pattern as a read path that saw less of it would report it: one finder box (dmbox, the
// top-left one where found), or the two ArUco markers alone (ids+registry). Nullopt where the
// detection lacks those sub-markers.
std::optional<detect::PatternDetection> onlyBox(const detect::PatternDetection& p) {
    if (!p.dm_top_left && !p.dm_bottom_right) return std::nullopt;
    detect::PatternDetection q = p;
    q.aruco_top_right.reset();
    q.aruco_bottom_left.reset();
    if (q.dm_top_left) q.dm_bottom_right.reset();
    return q;
}
std::optional<detect::PatternDetection> onlyArucos(const detect::PatternDetection& p) {
    if (!p.aruco_top_right || !p.aruco_bottom_left) return std::nullopt;
    detect::PatternDetection q = p;
    q.dm_top_left.reset();
    q.dm_bottom_right.reset();
    return q;
}

void printRow(const char* set, const char* method, const Errors& e) {
    std::printf("| %-22s | %-26s | %4d/%-4d | %6.3f %6.3f | %6.3f %6.3f | %6.3f %6.3f | %6.3f %6.3f | %5d |\n", set,
                method, e.found(), e.attempts, percentile(e.translation, 0.5), percentile(e.translation, 0.95),
                percentile(e.lateral, 0.5), percentile(e.lateral, 0.95), percentile(e.yaw, 0.5),
                percentile(e.yaw, 0.95), percentile(e.rotation, 0.5), percentile(e.rotation, 0.95), e.flips);
}

void printHeader() {
    std::printf("| %-22s | %-26s | %9s | %13s | %13s | %13s | %13s | %5s |\n", "frames", "method", "posed",
                "transl. mm", "lateral mm", "yaw deg", "rotation deg", "flips");
    std::printf("| %-22s | %-26s | %9s | %13s | %13s | %13s | %13s | %5s |\n", "", "", "", "med  p95", "med  p95",
                "med  p95", "med  p95", "");
    std::printf("|%s|%s|%s|%s|%s|%s|%s|%s|\n", std::string(24, '-').c_str(), std::string(28, '-').c_str(),
                std::string(11, '-').c_str(), std::string(15, '-').c_str(), std::string(15, '-').c_str(),
                std::string(15, '-').c_str(), std::string(15, '-').c_str(), std::string(7, '-').c_str());
}

sim::SceneOptions sceneOptions(std::uint32_t seed, int occluders) {
    sim::SceneOptions o;
    o.seed = seed;
    o.blur_sigma_px = 0.8;
    o.noise_sigma = 2.5;
    o.falloff = 0.3;
    o.background = static_cast<sim::Background>(seed % 4);
    o.occluding_circles = occluders;
    return o;
}

int parseArg(const char* s, int fallback) {
    int v = fallback;
    const std::string_view a(s);
    const auto r = std::from_chars(a.data(), a.data() + a.size(), v);
    return (r.ec == std::errc() && v > 0) ? v : fallback;
}

} // namespace

// Median microseconds per frame of `pass` (which poses every frame once) over 7 passes.
template <typename Pass>
double medianMicroseconds(std::size_t frames, Pass pass) {
    std::vector<double> per_frame;
    for (int k = 0; k < 7; ++k) {
        const auto t0 = std::chrono::steady_clock::now();
        pass();
        const std::chrono::duration<double, std::micro> d = std::chrono::steady_clock::now() - t0;
        per_frame.push_back(d.count() / static_cast<double>(frames));
    }
    return percentile(per_frame, 0.5);
}

void printPoseTimes(const std::vector<pose::Correspondences>& frames, const pose::CameraIntrinsics& cam) {
    if (frames.empty()) return;
    int valid = 0;
    const double tracked = medianMicroseconds(frames.size(), [&] {
        pose::PoseTracker t;
        valid = 0;
        for (std::size_t k = 0; k < frames.size(); ++k)
            valid += t.update("p", static_cast<std::int64_t>(k), frames[k], cam).valid() ? 1 : 0;
    });
    const double cold = medianMicroseconds(frames.size(), [&] {
        for (const auto& f : frames)
            static_cast<void>(pose::estimatePose(f, cam));
    });
    const double opencv = medianMicroseconds(frames.size(), [&] {
        for (const auto& f : frames) {
            cv::Vec3d rvec, tvec;
            cv::solvePnP(f.object, f.image, cam.matrix, cam.distortion, rvec, tvec, false, cv::SOLVEPNP_IPPE);
            cv::solvePnPRefineLM(f.object, f.image, cam.matrix, cam.distortion, rvec, tvec);
        }
    });
    std::printf("\npose time on the approach's %zu frames (%d valid tracked), median us per frame:\n"
                "| estimate | us | ratio to OpenCV IPPE + RefineLM |\n|---|---|---|\n"
                "| tracked (IPPE, LM from both branches and the previous pose) | %.1f | %.2f |\n"
                "| cold (IPPE, LM from both branches) | %.1f | %.2f |\n"
                "| OpenCV solvePnP IPPE + solvePnPRefineLM | %.1f | 1.00 |\n",
                frames.size(), valid, tracked, tracked / opencv, cold, cold / opencv, opencv);
}

static int run(int argc, char** argv) {
    const int views = argc > 1 ? parseArg(argv[1], 40) : 40;
    const int sequence_frames = argc > 2 ? parseArg(argv[2], 1000) : 1000;
    marker::MarkerRequest req;
    req.payload = "DAH-pattern";
    req.size_mm = kSizeMm;
    const marker::Marker m = marker::buildMarker(req).value();
    const int aruco_id = m.ids->top_right;
    sim::CameraModel sc;
    sc.fx = sc.fy = 900;
    pose::CameraIntrinsics cam;
    cam.matrix = sc.matrix();
    ArucoBaseline baseline;

    std::printf("fima pose bench: 50 mm DAH, 1280x720, f = 900 px, blur 0.8 px, noise 2.5 grey levels\n\n");
    printHeader();
    for (int occluders : {0, 10}) {
        for (double distance : {80.0, 100.0, 150.0, 200.0, 250.0}) {
            Methods r;
            for (int i = 0; i < views; ++i) {
                const auto seed = static_cast<std::uint32_t>(1000 * distance + i + occluders * 7919);
                cv::RNG rng(seed);
                // Off-centre by as much as keeps the pattern (and its quiet zone) in the frame.
                const double half_px = 0.5 * 1.3 * kSizeMm * sc.fx / distance;
                const double max_offset = std::max(0.0, (sc.height / 2.0 - half_px - 10) * distance / sc.fx);
                // A random view; where its tilt takes the pattern out of the frame, a centred one.
                sim::Pose truth_sim = sim::facingPose(
                    distance, rng.uniform(-35.0, 35.0), rng.uniform(-20.0, 20.0), rng.uniform(-180.0, 180.0),
                    {rng.uniform(-max_offset, max_offset), rng.uniform(-max_offset, max_offset)});
                if (!sim::renderScene(m, sc, truth_sim, sceneOptions(seed, 0)).ok()) {
                    truth_sim.translation = {0, 0, truth_sim.translation[2]};
                }
                const auto scene = sim::renderScene(m, sc, truth_sim, sceneOptions(seed, occluders));
                if (!scene) continue;
                const pose::RigidTransform truth{truth_sim.rotation, truth_sim.translation};
                ++r.all.attempts;
                ++r.outer.attempts;
                ++r.aruco.attempts;
                ++r.box.attempts;
                ++r.ids.attempts;
                const auto det = detect::detect(scene->image);
                if (!det.patterns.empty()) {
                    const auto& p = det.patterns.front();
                    const auto a =
                        pose::estimatePose(pose::patternCorrespondences(p, kSizeMm), cam, std::nullopt, accuracy());
                    if (a.valid()) record(r.all, a.camera_from_target, truth);
                    for (auto [part, errors] : {std::pair{onlyBox(p), &r.box}, std::pair{onlyArucos(p), &r.ids}}) {
                        if (!part) continue;
                        const auto e = pose::estimatePose(pose::patternCorrespondences(*part, kSizeMm), cam,
                                                          std::nullopt, accuracy());
                        if (e.valid()) record(*errors, e.camera_from_target, truth);
                    }
                    const auto o =
                        pose::estimatePose(pose::patternCorrespondences(p, kSizeMm, pose::CornerSet::OuterOnly), cam,
                                           std::nullopt, accuracy());
                    if (o.valid()) record(r.outer, o.camera_from_target, truth);
                }
                if (const auto b = baseline.estimate(scene->image, aruco_id, cam)) record(r.aruco, *b, truth);
            }
            char set[64];
            std::snprintf(set, sizeof set, "%s %3.0f mm", occluders ? "occluded" : "clean", distance);
            printRow(set, "DAH all corners", r.all);
            printRow(set, "DAH 4 outer corners", r.outer);
            printRow(set, "single ArUco IPPE_SQUARE", r.aruco);
            printRow(set, "DAH one box (dmbox)", r.box);
            printRow(set, "DAH two ArUcos (ids)", r.ids);
        }
    }

    // The docking approach: 250 -> 80 mm, lateral offset and heading shrinking to zero, a little
    // sway, as consecutive frames of one sequence.
    Methods s;
    pose::PoseTracker tracker(accuracyTracker());
    std::vector<pose::Correspondences> approach_points; // the frames' corners, for the timing below
    std::optional<pose::RigidTransform> last_all, last_outer, last_aruco;
    auto flip = [](std::optional<pose::RigidTransform>& last, const pose::RigidTransform& now, Errors& e) {
        if (last && pose::rotationAngleDeg(last->rotation, now.rotation) > 5) ++e.flips;
        last = now;
    };
    for (int k = 0; k < sequence_frames; ++k) {
        const double f = static_cast<double>(k) / std::max(1, sequence_frames - 1);
        const double distance = 250 - 170 * f;
        const double sway = std::sin(f * 6 * CV_PI);
        const sim::Pose truth_sim = sim::facingPose(distance, 18 * (1 - f) + 2 * sway, 6 * (1 - f), 1.5 * sway,
                                                    {25 * (1 - f) * (1 + 0.2 * sway), -8 * (1 - f)});
        const auto scene = sim::renderScene(m, sc, truth_sim, sceneOptions(static_cast<std::uint32_t>(k + 1), 0));
        if (!scene) continue;
        const pose::RigidTransform truth{truth_sim.rotation, truth_sim.translation};
        ++s.all.attempts;
        ++s.outer.attempts;
        ++s.aruco.attempts;
        const auto det = detect::detect(scene->image);
        if (!det.patterns.empty()) {
            const auto& p = det.patterns.front();
            const auto a = tracker.update(p.payload, k, pose::patternCorrespondences(p, kSizeMm), cam);
            approach_points.push_back(pose::patternCorrespondences(p, kSizeMm));
            if (a.valid()) {
                record(s.all, a.camera_from_target, truth);
                flip(last_all, a.camera_from_target, s.all);
            }
            const auto o = pose::estimatePose(pose::patternCorrespondences(p, kSizeMm, pose::CornerSet::OuterOnly), cam,
                                              std::nullopt, accuracy());
            if (o.valid()) {
                record(s.outer, o.camera_from_target, truth);
                flip(last_outer, o.camera_from_target, s.outer);
            }
        }
        if (const auto b = baseline.estimate(scene->image, aruco_id, cam)) {
            record(s.aruco, *b, truth);
            flip(last_aruco, *b, s.aruco);
        }
    }
    printRow("approach 250->80 mm", "DAH all corners, tracked", s.all);
    printRow("approach 250->80 mm", "DAH 4 outer corners", s.outer);
    printRow("approach 250->80 mm", "single ArUco IPPE_SQUARE", s.aruco);
    std::printf("\nposed: frames with a valid pose / frames rendered. Errors over each method's own posed frames.\n"
                "lateral: the camera's position along the pattern's x; yaw: rotation about the pattern's vertical;\n"
                "flips: consecutive frames whose rotations differ by more than 5 degrees.\n");
    printPoseTimes(approach_points, cam);
    return 0;
}

int main(int argc, char** argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception& e) { std::fprintf(stderr, "fima_pose_bench: %s\n", e.what()); }
    return 1;
}
