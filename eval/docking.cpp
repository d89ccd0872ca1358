#include "eval/docking.hpp"

#include <algorithm>
#include <atomic>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <random>
#include <string_view>
#include <thread>

#include "core/calib/calibration.hpp"
#include "core/common/csv.hpp"
#include "core/detect/detector.hpp"
#include "core/pose/docking.hpp"
#include "core/pose/pattern_points.hpp"
#include "core/pose/pose_stage.hpp"
#include "core/sim/scene.hpp"
#include "eval/readers.hpp"

namespace fima::eval {
namespace {

constexpr double kDeg = 180.0 / CV_PI;

double wrapDeg(double a) {
    while (a > 180)
        a -= 360;
    while (a < -180)
        a += 360;
    return a;
}

// `p` composed with the motion `d` expressed in p's own frame.
Planar compose(const Planar& p, const Planar& d) {
    const double t = p.theta_deg / kDeg;
    return {p.x + std::cos(t) * d.x - std::sin(t) * d.y, p.y + std::sin(t) * d.x + std::cos(t) * d.y,
            wrapDeg(p.theta_deg + d.theta_deg)};
}
// `q` in the frame of `p`.
Planar relative(const Planar& p, const Planar& q) {
    const double t = p.theta_deg / kDeg, dx = q.x - p.x, dy = q.y - p.y;
    return {std::cos(t) * dx + std::sin(t) * dy, -std::sin(t) * dx + std::cos(t) * dy,
            wrapDeg(q.theta_deg - p.theta_deg)};
}

// The station: the pattern at the world origin, `height` above the floor, its face towards -x
// (pattern x = world -y, pattern y = world z, pattern z = world -x).
pose::RigidTransform worldFromPattern(double height) {
    return {cv::Matx33d(0, 0, -1, -1, 0, 0, 0, 1, 0), {0, 0, height}};
}

pose::RigidTransform worldFromBase(const Planar& p) {
    const double t = p.theta_deg / kDeg;
    return {cv::Matx33d(std::cos(t), -std::sin(t), 0, std::sin(t), std::cos(t), 0, 0, 0, 1), {p.x, p.y, 0}};
}

} // namespace

pose::DockingGeometry dockingGeometry(const DockingSpec& s) {
    pose::DockingGeometry g;
    g.camera.position_mm = {s.camera_forward_mm, 0, s.camera_height_mm};
    g.target.offset_mm = {0, -s.camera_height_mm, s.camera_forward_mm + s.dock_distance_mm};
    return g;
}

Planar dockedPose(const DockingSpec& s) { return {-(s.camera_forward_mm + s.dock_distance_mm), 0, 0}; }

pose::RigidTransform cameraFromPattern(const DockingSpec& s, const Planar& base) {
    return (worldFromBase(base) * pose::baseFromCamera(dockingGeometry(s).camera)).inverse() *
           worldFromPattern(s.camera_height_mm);
}

Planar relativePose(const Planar& p, const Planar& q) { return relative(p, q); }
Planar composePose(const Planar& p, const Planar& d) { return compose(p, d); }

Status validate(const DockingSpec& s) {
    if (s.trials < 1 || s.trials > 1000000) return invalidArgument("trials must be 1..1000000");
    if (s.workers < 0 || s.workers > 256) return invalidArgument("workers must be 0..256");
    if (!(s.marker_size_mm >= 10 && s.marker_size_mm <= 1000))
        return invalidArgument("marker size must be 10..1000 mm");
    if (!(s.dock_distance_mm >= 30 && s.dock_distance_mm <= 2000)) {
        return invalidArgument("docked camera distance must be 30..2000 mm");
    }
    if (!(s.predock_back_mm >= 0 && s.predock_back_mm <= 2000))
        return invalidArgument("pre-dock distance must be 0..2000 mm");
    for (const double v : {s.loc_sd_mm, s.loc_sd_deg, s.nav_tolerance_mm, s.nav_tolerance_deg, s.odom_scale_sd,
                           s.odom_turn_sd, s.exposure_ms}) {
        if (!(v >= 0 && v < 1e4)) return invalidArgument("noise and tolerance settings must be 0 or more");
    }
    if (!(s.timeout_s > 0 && s.max_speed_mm_s > 0 && s.max_turn_deg_s > 0 && s.stop_mm > 0 && s.stop_deg > 0 &&
          s.stop_sd_x_mm > 0 && s.stop_sd_y_mm > 0 && s.stop_sd_theta_deg > 0)) {
        return invalidArgument("controller limits must be positive");
    }
    if (s.payload.empty()) return invalidArgument("the payload must not be empty");
    return sim::validateCamera(s.camera.geometry);
}

namespace {

// What every trial of a case shares (read-only).
struct CaseContext {
    const DockingSpec& spec;
    const marker::Marker& marker;
    const sim::CameraModel& cam;
    pose::CameraIntrinsics intrinsics;
    pose::DockingGeometry geometry;
    Planar docked;
    Planar predock;
    CameraSetup setup;
    double frame_period = 0;
};

// Trial `n` of a case: its random draws come from the spec's seed and n alone, so a trial's result
// does not depend on which thread runs it or on the trials before it.
DockingTrial runTrial(const CaseContext& ctx, int n, detect::Detector& detector, detect::DetectionResult& result) {
    const DockingSpec& spec = ctx.spec;
    const sim::CameraModel& cam = ctx.cam;
    const Planar& docked = ctx.docked;
    const double frame_period = ctx.frame_period;
    constexpr double kDt = 0.005; // control period, s
    std::mt19937 rng(spec.seed * 7919U + static_cast<std::uint32_t>(n));
    std::normal_distribution<double> g(0, 1);
    std::uniform_real_distribution<double> u(-1, 1);
    DockingTrial trial;
    // Navigation stops where the robot believes the goal is, within its tolerance; it is
    // really off by its localisation error.
    const auto navigateTo = [&](const Planar& goal) {
        const Planar stop = compose(
            goal, {spec.nav_tolerance_mm * u(rng), spec.nav_tolerance_mm * u(rng), spec.nav_tolerance_deg * u(rng)});
        return compose(stop, {spec.loc_sd_mm * g(rng), spec.loc_sd_mm * g(rng), spec.loc_sd_deg * g(rng)});
    };
    trial.nav_error = relative(docked, navigateTo(docked));

    // Docking: from the pre-dock pose, steered by the detector's poses.
    Planar truth = navigateTo(ctx.predock);
    Planar odom{0, 0, 0}; // the robot's odometry (its own frame, drifting)
    sim::SceneOptions imaging = drawImaging(ctx.setup, spec.dock_distance_mm + spec.predock_back_mm, rng);
    imaging.motion_blur_px = 0;
    pose::PoseStage stage; // the server pipeline's ordered stage, with the reader's defaults
    const bool traced = n == spec.trace_trial;
    bool have_target = false;
    Planar target_odom; // the docked pose in odometry coordinates, from the last frame read
    Planar target_sd;   // that reading's docking standard deviations
    struct Pending {
        double due = 0;
        Planar odom_at_capture;
        Planar target_in_base;
        Planar sd; // the docking output's standard deviations
        bool valid = false;
    };
    std::vector<Pending> pending;
    double v = 0, w = 0, next_frame = 0, t = 0;
    std::int64_t frame_index = 0;
    const auto steps = static_cast<long>(std::ceil(spec.timeout_s / kDt));
    for (long step_index = 0; step_index < steps; ++step_index) {
        t = static_cast<double>(step_index) * kDt;
        if (t + 1e-9 >= next_frame) { // a frame is exposed now, read one period later
            next_frame += frame_period;
            const pose::RigidTransform camera_from_pattern = cameraFromPattern(spec, truth);
            sim::Pose p{camera_from_pattern.rotation, camera_from_pattern.translation};
            imaging.seed = static_cast<std::uint32_t>(rng());
            const double dist = cv::norm(p.translation);
            if (imaging.fill_reference_mm > 0) { // the exposure loop follows the pattern
                imaging.fill_reference_mm = dist;
                imaging.background_range_mm = 3 * dist;
            }
            imaging.motion_blur_px = spec.exposure_ms / 1000 * (std::abs(v) * 0.2 + std::abs(w) * dist) * cam.fx / dist;
            imaging.motion_blur_deg = 0;
            Pending obs{t + frame_period, odom, {}, {}, false};
            ++trial.frames;
            if (auto scene = sim::renderScene(ctx.marker, cam, p, imaging)) {
                detector.detect(scene->image, result);
                const auto poses =
                    stage.poseFrame(frame_index, result, ctx.intrinsics, spec.marker_size_mm, ctx.geometry);
                DockingFrame seen;
                for (std::size_t i = 0; i < result.patterns.size(); ++i) {
                    if (result.patterns[i].payload != spec.payload) continue;
                    seen.read = true;
                    seen.read_by = result.patterns[i].read_by;
                    seen.pose = poses[i].pose;
                    if (poses[i].docking)
                        seen.docking_sd = {poses[i].docking->x_sd_mm, poses[i].docking->y_sd_mm,
                                           poses[i].docking->theta_sd_deg};
                    // The controller acts on "docking valid" only, as a PLC gating on it would.
                    if (!poses[i].docking_valid) break;
                    const pose::DockingOutput& d = *poses[i].docking;
                    obs.target_in_base = {d.x_mm, d.y_mm, d.theta_deg};
                    obs.sd = {d.x_sd_mm, d.y_sd_mm, d.theta_sd_deg};
                    obs.valid = true;
                    ++trial.read;
                    break;
                }
                if (traced) {
                    seen.t_s = t;
                    seen.truth = relative(docked, truth);
                    seen.valid = obs.valid;
                    seen.target_seen = obs.target_in_base;
                    const pose::DockingOutput d = pose::dockingOutput(camera_from_pattern, ctx.geometry);
                    seen.target_true = {d.x_mm, d.y_mm, d.theta_deg};
                    trial.trace.push_back(seen);
                }
            }
            ++frame_index;
            pending.push_back(obs);
        }
        for (auto it = pending.begin(); it != pending.end();) {
            if (it->due > t + 1e-9) {
                ++it;
                continue;
            }
            if (it->valid) {
                target_odom = compose(it->odom_at_capture, it->target_in_base);
                target_sd = it->sd;
                have_target = true;
            }
            it = pending.erase(it);
        }
        if (!have_target) continue; // waits for its first reading
        // Path following onto the docked axis (a differential drive cannot move sideways): forward
        // along it, steering the lateral error and the heading down over a length of kSettleMm
        // (critically damped in distance travelled); at the dock line, turn onto the heading.
        const Planar r = relative(target_odom, odom); // the robot in the docked frame, as estimated
        const double heading = r.theta_deg / kDeg, max_w = spec.max_turn_deg_s / kDeg;
        if (r.x > -spec.stop_mm) {
            if (std::abs(r.theta_deg) < spec.stop_deg) {
                // Docked only on a reading precise enough to say so (a PLC's own limit on the
                // reported deviations); else stand still and wait for one, or time out.
                if (target_sd.x <= spec.stop_sd_x_mm && target_sd.y <= spec.stop_sd_y_mm &&
                    target_sd.theta_deg <= spec.stop_sd_theta_deg) {
                    trial.docked = true;
                    break;
                }
                v = 0;
                w = 0;
            } else {
                v = 0;
                w = std::clamp(-3.0 * heading, -max_w, max_w);
            }
        } else {
            constexpr double kSettleMm = 25;
            v = std::clamp(1.5 * -r.x, 3.0, spec.max_speed_mm_s);
            w = std::clamp(-v * (r.y / (kSettleMm * kSettleMm) + 2.0 / kSettleMm * std::sin(heading)), -max_w, max_w);
        }
        const Planar step{v * kDt, 0, w * kDt * kDeg};
        truth = compose(truth, step);
        odom = compose(
            odom, {step.x * (1 + spec.odom_scale_sd * g(rng)), 0, step.theta_deg * (1 + spec.odom_turn_sd * g(rng))});
    }
    trial.time_s = t;
    trial.dock_error = relative(docked, truth);
    return trial;
}

} // namespace

Expected<std::vector<DockingTrial>> runDocking(const DockingSpec& spec, const DockingCase& c,
                                               const std::function<void(std::size_t, std::size_t)>& progress) {
    if (auto st = validate(spec); !st) return st.error();
    if (!(c.rate_hz >= 1 && c.rate_hz <= 1000)) return invalidArgument("camera rate must be 1..1000 Hz");
    marker::MarkerRequest req;
    req.payload = spec.payload;
    req.size_mm = spec.marker_size_mm;
    auto m = marker::buildMarker(req);
    if (!m) return m.error();
    auto registry = plantRegistry({spec.payload}, 2000);
    if (!registry) return registry.error();
    const detect::DetectorOptions options = readerOptions(Reader::DahFima, *registry);
    const calib::CameraCalibration cal = calib::calibrationOfModel(spec.camera.geometry);
    CaseContext ctx{spec,
                    *m,
                    spec.camera.geometry,
                    {cal.camera_matrix, cal.distortion},
                    dockingGeometry(spec),
                    dockedPose(spec),
                    {},
                    spec.camera,
                    1.0 / c.rate_hz};
    ctx.predock = compose(ctx.docked, {-spec.predock_back_mm, 0, 0});
    ctx.setup.room_light = c.room_light;

    // Trials are independent: `workers` threads take the next one in turn, each with its own detector.
    const auto total = static_cast<std::size_t>(spec.trials);
    const unsigned cores = std::max(1U, std::thread::hardware_concurrency());
    const std::size_t workers = std::min<std::size_t>(total, spec.workers > 0 ? spec.workers : cores);
    std::vector<DockingTrial> trials(total);
    std::atomic<std::size_t> next{0};
    std::mutex progress_mutex;
    std::size_t done = 0;
    const auto work = [&] {
        detect::Detector detector(options);
        detect::DetectionResult result;
        for (std::size_t n = next++; n < total; n = next++) {
            trials[n] = runTrial(ctx, static_cast<int>(n), detector, result);
            const std::lock_guard lock(progress_mutex);
            ++done;
            if (progress) progress(done, total);
        }
    };
    std::vector<std::thread> threads;
    for (std::size_t i = 1; i < workers; ++i)
        threads.emplace_back(work);
    work();
    for (auto& t : threads)
        t.join();
    return trials;
}

namespace {

constexpr std::string_view kCaseMagic = "fima-eval-docking-case v1 program-crc32=";

// `field`, the whole of it, as a number.
template <typename T>
bool whole(const std::string& field, T& v) {
    const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
    return ec == std::errc() && end == field.data() + field.size();
}

} // namespace

std::string caseKey(const DockingSpec& spec, const DockingCase& c) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "seed=%u trials=%d camera=%s rate=%.17g light=%s", spec.seed, spec.trials,
                  spec.camera.visible ? "visible" : "infrared", c.rate_hz, c.room_light ? "on" : "off");
    return buf;
}

std::string caseTrialsText(const std::string& key, std::uint32_t program_crc32,
                           const std::vector<DockingTrial>& trials) {
    char crc[16];
    std::snprintf(crc, sizeof crc, "%08x ", program_crc32);
    std::string text = std::string(kCaseMagic) + crc + key + "\n";
    char line[400];
    for (const auto& t : trials) {
        std::snprintf(line, sizeof line, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d,%.17g,%d\n", t.nav_error.x,
                      t.nav_error.y, t.nav_error.theta_deg, t.dock_error.x, t.dock_error.y, t.dock_error.theta_deg,
                      t.frames, t.read, t.time_s, t.docked ? 1 : 0);
        text += line;
    }
    return text;
}

Expected<SavedCase> parseCaseTrials(const std::string& text, const std::string& key, int count) {
    SavedCase saved;
    // "<magic><8 hex digits> <key>", then the trials as CSV.
    const std::string_view head = std::string_view(text).substr(0, text.find('\n'));
    const std::size_t hex = kCaseMagic.size();
    if (head.substr(0, hex) != kCaseMagic || head.size() < hex + 9 || head[hex + 8] != ' ' ||
        std::from_chars(head.data() + hex, head.data() + hex + 8, saved.program_crc32, 16).ptr !=
            head.data() + hex + 8) {
        return invalidArgument("not a saved docking case");
    }
    if (head.substr(hex + 9) != key) return invalidArgument("saved for other settings");
    auto rows = parseCsv(std::string_view(text).substr(std::min(text.size(), head.size() + 1)));
    if (!rows) return rows.error();
    for (const CsvRow& row : *rows) {
        const std::string where = "line " + std::to_string(row.line + 1) + ": "; // after the key's line
        const auto& f = row.fields;
        DockingTrial t;
        int docked = 0;
        if (f.size() != 10 || !whole(f[0], t.nav_error.x) || !whole(f[1], t.nav_error.y) ||
            !whole(f[2], t.nav_error.theta_deg) || !whole(f[3], t.dock_error.x) || !whole(f[4], t.dock_error.y) ||
            !whole(f[5], t.dock_error.theta_deg) || !whole(f[6], t.frames) || !whole(f[7], t.read) ||
            !whole(f[8], t.time_s) || !whole(f[9], docked)) {
            return invalidArgument(where + "not a trial (10 numbers)");
        }
        const double values[] = {t.nav_error.x,  t.nav_error.y,  t.nav_error.theta_deg,
                                 t.dock_error.x, t.dock_error.y, t.dock_error.theta_deg,
                                 t.time_s};
        const bool finite =
            std::all_of(std::begin(values), std::end(values), [](double v) { return std::isfinite(v); });
        if (!finite || t.frames < 0 || t.read < 0 || t.read > t.frames || t.time_s < 0 || (docked != 0 && docked != 1))
            return invalidArgument(where + "a value out of range");
        t.docked = docked == 1;
        saved.trials.push_back(t);
    }
    if (static_cast<int>(saved.trials.size()) != count) {
        return invalidArgument("holds " + std::to_string(saved.trials.size()) + " trials, not " +
                               std::to_string(count));
    }
    return saved;
}

DockingSummary summarise(const std::vector<DockingTrial>& trials) {
    DockingSummary s;
    s.trials = static_cast<int>(trials.size());
    if (trials.empty()) return s;
    int frames = 0, read = 0;
    const auto axis = [&](auto nav_of, auto dock_of) {
        AxisSummary a;
        double nmin = 1e300, nmax = -1e300, dmin = 1e300, dmax = -1e300, ns = 0, ns2 = 0, ds = 0, ds2 = 0;
        for (const auto& t : trials) {
            const double n = nav_of(t), d = dock_of(t);
            nmin = std::min(nmin, n);
            nmax = std::max(nmax, n);
            dmin = std::min(dmin, d);
            dmax = std::max(dmax, d);
            ns += n;
            ns2 += n * n;
            ds += d;
            ds2 += d * d;
        }
        const double k = static_cast<double>(trials.size());
        a.nav_range = nmax - nmin;
        a.dock_range = dmax - dmin;
        a.improvement = a.nav_range > 0 ? 1 - a.dock_range / a.nav_range : 0;
        a.nav_sd = std::sqrt(std::max(0.0, ns2 / k - (ns / k) * (ns / k)));
        a.dock_sd = std::sqrt(std::max(0.0, ds2 / k - (ds / k) * (ds / k)));
        return a;
    };
    s.x =
        axis([](const DockingTrial& t) { return t.nav_error.x; }, [](const DockingTrial& t) { return t.dock_error.x; });
    s.y =
        axis([](const DockingTrial& t) { return t.nav_error.y; }, [](const DockingTrial& t) { return t.dock_error.y; });
    s.theta = axis([](const DockingTrial& t) { return t.nav_error.theta_deg; },
                   [](const DockingTrial& t) { return t.dock_error.theta_deg; });
    for (const auto& t : trials) {
        frames += t.frames;
        read += t.read;
        s.docked += t.docked ? 1 : 0;
    }
    s.read_share = frames > 0 ? static_cast<double>(read) / frames : 0;
    return s;
}

} // namespace fima::eval
