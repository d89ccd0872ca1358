#include "eval/pose_validity.hpp"

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <random>
#include <thread>

#include "core/calib/calibration.hpp"
#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "eval/camera_model.hpp"
#include "eval/docking.hpp"
#include "eval/readers.hpp"

namespace fima::eval {
namespace {

constexpr double kMinDistanceMm = 100, kMaxDistanceMm = 250;

// The camera and print of one approach or view under `lighting`.
sim::SceneOptions imagingFor(Lighting lighting, double distance_mm, std::mt19937& rng) {
    CameraSetup setup;
    switch (lighting) {
    case Lighting::VisibleLightsOff:
        setup.visible = true;
        setup.room_light = false;
        break;
    case Lighting::FillLightWeak:
        setup.fill_light = 0.25;
        break;
    case Lighting::FillLightFailed:
        setup.fill_light = 0.0;
        break;
    default:
        break;
    }
    sim::SceneOptions o = drawImaging(setup, distance_mm, rng);
    std::uniform_real_distribution<double> u(0, 1);
    if (lighting == Lighting::LowContrast) o.ink_reflectance = o.paper_reflectance * (0.45 + 0.2 * u(rng));
    if (lighting == Lighting::HeavyNoise) {
        o.noise_sigma = 8 + 16 * u(rng);
        o.shot_noise *= 4;
    }
    o.background = static_cast<sim::Background>(rng() % 4);
    return o;
}

// The pattern's pose error against the truth: translation (mm) and rotation (degrees).
void poseError(const pose::RigidTransform& est, const pose::RigidTransform& truth, double& mm, double& deg) {
    mm = cv::norm(est.translation - truth.translation);
    deg = pose::rotationAngleDeg(est.rotation, truth.rotation);
}

struct Job {
    Lighting lighting;
    bool sequence;
    int group;
};

struct Context {
    const PoseValiditySpec& spec;
    const marker::Marker& marker;
    sim::CameraModel cam;
    pose::CameraIntrinsics intrinsics;
    pose::DockingGeometry geometry;
    double size_mm = 50;
    std::string payload;
};

// The views of one job: an approach (250 -> 100 mm, offset and heading shrinking, with sway) or
// one random view.
std::vector<sim::Pose> jobPoses(const Context& ctx, const Job& job, std::mt19937& rng) {
    std::uniform_real_distribution<double> u(-1, 1);
    std::vector<sim::Pose> out;
    if (!job.sequence) {
        const double d = kMinDistanceMm + (kMaxDistanceMm - kMinDistanceMm) * (0.5 + 0.5 * u(rng));
        const double half_px = 0.5 * 1.3 * ctx.size_mm * ctx.cam.fx / d;
        const double max_offset = std::max(0.0, (ctx.cam.height / 2.0 - half_px - 10) * d / ctx.cam.fx);
        out.push_back(
            sim::facingPose(d, 30 * u(rng), 15 * u(rng), 10 * u(rng), {max_offset * u(rng), max_offset * u(rng)}));
        return out;
    }
    const double yaw0 = 15 * u(rng), pitch0 = 8 * u(rng), x0 = 30 * u(rng), y0 = 15 * u(rng), phase = 3 * u(rng);
    const int n = ctx.spec.frames_per_sequence;
    for (int k = 0; k < n; ++k) {
        const double f = static_cast<double>(k) / std::max(1, n - 1);
        const double sway = std::sin(phase + f * 5 * CV_PI);
        out.push_back(sim::facingPose(kMaxDistanceMm - (kMaxDistanceMm - kMinDistanceMm) * f,
                                      yaw0 * (1 - f) + 1.5 * sway, pitch0 * (1 - f), 1.0 * sway,
                                      {x0 * (1 - f) + 2 * sway, y0 * (1 - f)}));
    }
    return out;
}

void runJob(const Context& ctx, const Job& job, detect::Detector& detector, std::vector<PoseSample>& out) {
    const PoseValiditySpec& spec = ctx.spec;
    std::mt19937 rng(spec.seed * 7919U + static_cast<std::uint32_t>(job.lighting) * 104729U +
                     static_cast<std::uint32_t>(job.group) * 2U + (job.sequence ? 1U : 0U));
    const std::vector<sim::Pose> poses = jobPoses(ctx, job, rng);
    sim::SceneOptions imaging = imagingFor(job.lighting, poses.front().translation[2], rng);
    pose::PoseStage stage(spec.poser);
    detect::DetectionResult result;
    for (std::size_t k = 0; k < poses.size(); ++k) {
        const sim::Pose& p = poses[k];
        if (!job.sequence) imaging = imagingFor(job.lighting, p.translation[2], rng);
        imaging.seed = static_cast<std::uint32_t>(rng());
        if (imaging.fill_reference_mm > 0) { // the exposure loop follows the pattern
            imaging.fill_reference_mm = p.translation[2];
            imaging.background_range_mm = 3 * p.translation[2];
        }
        auto scene = sim::renderScene(ctx.marker, ctx.cam, p, imaging);
        if (!scene) continue;
        PoseSample s;
        s.lighting = job.lighting;
        s.sequence = job.sequence;
        s.group = job.group;
        s.frame = static_cast<int>(k);
        s.distance_mm = p.translation[2];
        s.white = imaging.exposure * imaging.paper_reflectance;
        s.noise = imaging.noise_sigma;
        s.quality = detect::measureImageQuality(scene->image);
        detector.detect(scene->image, result);
        const auto poses_here =
            stage.poseFrame(static_cast<std::int64_t>(k), result, ctx.intrinsics, ctx.size_mm, ctx.geometry);
        const pose::RigidTransform truth{p.rotation, p.translation};
        for (std::size_t i = 0; i < result.patterns.size(); ++i) {
            const auto& pat = result.patterns[i];
            if (pat.payload != ctx.payload) continue;
            s.read = true;
            s.read_by = pat.read_by;
            s.submarkers = std::popcount(pat.found);
            s.pose = poses_here[i].pose;
            if (s.pose.status == pose::PoseStatus::TooFewPoints || s.pose.status == pose::PoseStatus::Degenerate) break;
            poseError(s.pose.camera_from_target, truth, s.error_mm, s.error_deg);
            const auto est = pose::dockingOutput(s.pose, ctx.geometry);
            s.dock_sd_x_mm = est.x_sd_mm;
            s.dock_sd_y_mm = est.y_sd_mm;
            s.dock_sd_theta_deg = est.theta_sd_deg;
            s.docking_valid = poses_here[i].docking_valid;
            const auto tru = pose::dockingOutput(truth, ctx.geometry);
            s.dock_dx_mm = est.x_mm - tru.x_mm;
            s.dock_dy_mm = est.y_mm - tru.y_mm;
            s.dock_dtheta_deg = est.theta_deg - tru.theta_deg;
            break;
        }
        out.push_back(std::move(s));
    }
}

std::string number(double v, int decimals) {
    char b[64];
    std::snprintf(b, sizeof b, "%.*f", decimals, std::isfinite(v) ? v : 0.0);
    return b;
}

double percentile95(std::vector<double> v) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(std::ceil(0.95 * static_cast<double>(v.size()))) - 1];
}

} // namespace

std::string_view lightingKey(Lighting l) {
    switch (l) {
    case Lighting::Infrared:
        return "infrared";
    case Lighting::VisibleLightsOff:
        return "visible-lights-off";
    case Lighting::FillLightWeak:
        return "fill-light-weak";
    case Lighting::FillLightFailed:
        return "fill-light-failed";
    case Lighting::LowContrast:
        return "low-contrast";
    case Lighting::HeavyNoise:
        return "heavy-noise";
    }
    return "?";
}

std::optional<Lighting> lightingFromKey(std::string_view key) {
    for (const Lighting l : kLightings)
        if (lightingKey(l) == key) return l;
    return std::nullopt;
}

pose::PoseStageOptions ruleOff() {
    pose::PoseStageOptions o;
    o.tracker.pose.validity = pose::anySolvedPose();
    o.docking.max_x_sd_mm = o.docking.max_y_sd_mm = o.docking.max_theta_sd_deg = 1e12;
    o.tracks.max_disagreement_mm = o.tracks.max_disagreement_deg = 1e12;
    return o;
}

Status validate(const PoseValiditySpec& s) {
    if (s.sequences < 0 || s.sequences > 10000) return invalidArgument("sequences must be 0..10000");
    if (s.frames_per_sequence < 1 || s.frames_per_sequence > 100000)
        return invalidArgument("frames per sequence must be 1..100000");
    if (s.single_views < 0 || s.single_views > 1000000) return invalidArgument("single views must be 0..1000000");
    if (s.sequences == 0 && s.single_views == 0) return invalidArgument("nothing to run: no sequence and no view");
    if (s.workers < 0 || s.workers > 256) return invalidArgument("workers must be 0..256");
    if (s.lightings.empty()) return invalidArgument("no lighting to run");
    if (!(s.max_error_mm > 0) || !(s.max_error_deg > 0)) return invalidArgument("error limits must be positive");
    return Done{};
}

Expected<PoseValidityRun> runPoseValidity(const PoseValiditySpec& spec) {
    if (auto st = validate(spec); !st) return st.error();
    const DockingSpec docking; // the docking evaluation's station and camera
    marker::MarkerRequest req;
    req.payload = docking.payload;
    req.size_mm = docking.marker_size_mm;
    auto m = marker::buildMarker(req);
    if (!m) return m.error();
    auto registry = plantRegistry({docking.payload}, 2000);
    if (!registry) return registry.error();
    const detect::DetectorOptions options = readerOptions(Reader::DahFima, *registry);
    const calib::CameraCalibration cal = calib::calibrationOfModel(docking.camera.geometry);
    Context ctx{spec,
                *m,
                docking.camera.geometry,
                {cal.camera_matrix, cal.distortion},
                dockingGeometry(docking),
                docking.marker_size_mm,
                docking.payload};

    std::vector<Job> jobs;
    for (const Lighting l : spec.lightings) {
        for (int i = 0; i < spec.sequences; ++i)
            jobs.push_back({l, true, i});
        for (int i = 0; i < spec.single_views; ++i)
            jobs.push_back({l, false, i});
    }
    std::vector<std::vector<PoseSample>> per_job(jobs.size());
    const unsigned cores = std::max(1U, std::thread::hardware_concurrency());
    const std::size_t workers = std::min<std::size_t>(jobs.size(), spec.workers > 0 ? spec.workers : cores);
    std::atomic<std::size_t> next{0};
    std::mutex error_mutex;
    std::string error;
    const auto work = [&] {
        try {
            detect::Detector detector(options);
            for (std::size_t j = next++; j < jobs.size(); j = next++)
                runJob(ctx, jobs[j], detector, per_job[j]);
        } catch (const std::exception& e) {
            const std::lock_guard lock(error_mutex);
            error = e.what();
        }
    };
    std::vector<std::thread> threads;
    for (std::size_t w = 1; w < workers; ++w)
        threads.emplace_back(work);
    work();
    for (auto& t : threads)
        t.join();
    if (!error.empty()) return Error{Error::Code::Internal, "pose validity run failed: " + error};
    PoseValidityRun run;
    for (auto& v : per_job)
        run.samples.insert(run.samples.end(), std::make_move_iterator(v.begin()), std::make_move_iterator(v.end()));
    run.rows = summarisePoseValidity(run.samples, spec);
    return run;
}

std::vector<PoseValidityRow> summarisePoseValidity(const std::vector<PoseSample>& samples,
                                                   const PoseValiditySpec& spec) {
    std::vector<PoseValidityRow> rows;
    for (const Lighting l : spec.lightings) {
        for (const bool sequence : {true, false}) {
            PoseValidityRow r;
            r.lighting = l;
            r.sequence = sequence;
            std::vector<double> mm, deg;
            for (const auto& s : samples) {
                if (s.lighting != l || s.sequence != sequence) continue;
                ++r.frames;
                r.read += s.read ? 1 : 0;
                if (!s.pose.valid()) continue;
                ++r.valid;
                mm.push_back(s.error_mm);
                deg.push_back(s.error_deg);
                if (s.error_mm > spec.max_error_mm || s.error_deg > spec.max_error_deg) ++r.wrong;
                r.max_error_mm = std::max(r.max_error_mm, s.error_mm);
                r.max_error_deg = std::max(r.max_error_deg, s.error_deg);
                if (!s.docking_valid) continue;
                ++r.docking_valid;
                if (std::abs(s.dock_dx_mm) > spec.max_docking_x_mm || std::abs(s.dock_dy_mm) > spec.max_docking_y_mm ||
                    std::abs(s.dock_dtheta_deg) > spec.max_docking_theta_deg)
                    ++r.wrong_docking;
            }
            r.p95_error_mm = percentile95(mm);
            r.p95_error_deg = percentile95(deg);
            if (r.frames > 0) rows.push_back(r);
        }
    }
    return rows;
}

std::string poseValidityMarkdown(const std::vector<PoseValidityRow>& rows, const PoseValiditySpec& spec) {
    std::string md = "| lighting | frames | read | valid | wrong (> " + number(spec.max_error_mm, 1) + " mm or " +
                     number(spec.max_error_deg, 1) + "°) | docking valid | docking off (> " +
                     number(spec.max_docking_x_mm, 0) + " mm x, " + number(spec.max_docking_y_mm, 0) + " mm y, " +
                     number(spec.max_docking_theta_deg, 0) +
                     "°) | error p95 mm / ° | largest mm / ° |\n"
                     "|---|---|---|---|---|---|---|---|---|\n";
    for (const auto& r : rows) {
        const auto share = [&](int n) {
            char b[48];
            std::snprintf(b, sizeof b, "%d (%.1f%%)", n, r.frames > 0 ? 100.0 * n / r.frames : 0.0);
            return std::string(b);
        };
        char line[512];
        std::snprintf(line, sizeof line, "| %s, %s | %d | %s | %s | %d | %s | %d | %.2f / %.2f | %.2f / %.2f |\n",
                      std::string(lightingKey(r.lighting)).c_str(), r.sequence ? "approaches" : "single views",
                      r.frames, share(r.read).c_str(), share(r.valid).c_str(), r.wrong, share(r.docking_valid).c_str(),
                      r.wrong_docking, r.p95_error_mm, r.p95_error_deg, r.max_error_mm, r.max_error_deg);
        md += line;
    }
    return md;
}

std::string poseSamplesCsv(const std::vector<PoseSample>& samples) {
    std::string csv = "lighting,kind,group,frame,distance_mm,white,noise,image_white,image_black,image_noise,read,read_"
                      "by,submarkers,status,valid,points,"
                      "outliers,rms_px,max_error_px,sd_x_mm,sd_y_mm,sd_z_mm,sd_rx_deg,sd_ry_deg,sd_rz_deg,ambiguous,"
                      "alternative_rms_px,alternative_angle_deg,seed,spread,error_mm,error_deg,dock_dx_mm,dock_dy_mm,"
                      "dock_dtheta_deg,dock_sd_x_mm,dock_sd_y_mm,dock_sd_theta_deg,docking_valid\n";
    for (const auto& s : samples) {
        const auto& e = s.pose;
        std::vector<std::string> f{std::string(lightingKey(s.lighting)),
                                   s.sequence ? "approach" : "view",
                                   std::to_string(s.group),
                                   std::to_string(s.frame),
                                   number(s.distance_mm, 2),
                                   number(s.white, 1),
                                   number(s.noise, 2),
                                   number(s.quality.white, 0),
                                   number(s.quality.black, 0),
                                   number(s.quality.noise, 2),
                                   s.read ? "1" : "0",
                                   std::string(detect::readByName(s.read_by)),
                                   std::to_string(s.submarkers),
                                   std::string(pose::statusName(e.status)),
                                   e.valid() ? "1" : "0",
                                   std::to_string(e.points),
                                   std::to_string(e.outliers),
                                   number(e.rms_px, 4),
                                   number(e.max_error_px, 4)};
        for (int i = 0; i < 3; ++i)
            f.push_back(number(e.translation_sd[i], 4));
        for (int i = 0; i < 3; ++i)
            f.push_back(number(e.rotation_sd_deg[i], 4));
        f.push_back(e.ambiguous ? "1" : "0");
        f.push_back(number(e.alternative_rms_px, 4));
        f.push_back(number(e.alternative_angle_deg, 3));
        f.push_back(std::string(pose::seedName(e.seed)));
        f.push_back(number(e.spread, 3));
        for (const double v : {s.error_mm, s.error_deg, s.dock_dx_mm, s.dock_dy_mm, s.dock_dtheta_deg, s.dock_sd_x_mm,
                               s.dock_sd_y_mm, s.dock_sd_theta_deg})
            f.push_back(number(v, 4));
        f.push_back(s.docking_valid ? "1" : "0");
        for (std::size_t i = 0; i < f.size(); ++i)
            csv += (i ? "," : "") + f[i];
        csv += "\n";
    }
    return csv;
}

} // namespace fima::eval
