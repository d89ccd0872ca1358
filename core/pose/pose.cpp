#include "core/pose/pose.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/pose/projection.hpp"

namespace fima::pose {
namespace {

// Two refined solutions closer than this are the same branch.
constexpr double kSameBranchDeg = 1.0;

cv::Matx33d rodrigues(const cv::Vec3d& w) {
    cv::Matx33d r;
    cv::Rodrigues(w, r);
    return r;
}

double huberWeight(double norm, double k) { return (k <= 0 || norm <= k) ? 1.0 : k / norm; }
double huberCost(double norm, double k) { return (k <= 0 || norm <= k) ? 0.5 * norm * norm : k * (norm - 0.5 * k); }

struct Fit {
    double cost = 0;
    double sq = 0; // sum of squared residual norms
    double max = 0;
    int outliers = 0;
};

Fit evaluate(const Correspondences& pts, const Projection& r, double k) {
    Fit f;
    for (std::size_t i = 0; i < pts.image.size(); ++i) {
        const double n = cv::norm(r.pixels[i] - pts.image[i]);
        f.cost += huberCost(n, k);
        f.sq += n * n;
        f.max = std::max(f.max, n);
        if (k > 0 && n > k) ++f.outliers;
    }
    return f;
}

// Normal equations J^T W J and J^T W r of the Huber-weighted problem.
void normalEquations(const Correspondences& pts, const Projection& r, double k, cv::Matx66d& a, cv::Vec6d& g) {
    a = cv::Matx66d::zeros();
    g = cv::Vec6d::all(0);
    for (std::size_t i = 0; i < pts.image.size(); ++i) {
        const cv::Point2d e = r.pixels[i] - pts.image[i];
        const double w = huberWeight(cv::norm(e), k);
        for (int row = 0; row < 2; ++row) {
            const cv::Vec6d& jr = row == 0 ? r.du[i] : r.dv[i];
            const double ev = row == 0 ? e.x : e.y;
            for (int c = 0; c < 6; ++c) {
                g[c] += w * jr[c] * ev;
                for (int d = c; d < 6; ++d)
                    a(c, d) += w * jr[c] * jr[d];
            }
        }
    }
    for (int c = 0; c < 6; ++c) // the lower triangle from the upper
        for (int d = 0; d < c; ++d)
            a(c, d) = a(d, c);
}

RigidTransform step(const RigidTransform& p, const cv::Vec6d& dx) {
    RigidTransform n;
    n.rotation = rodrigues({dx[0], dx[1], dx[2]}) * p.rotation;
    n.translation = p.translation + cv::Vec3d(dx[3], dx[4], dx[5]);
    return n;
}

bool finite(const RigidTransform& p) {
    for (int i = 0; i < 9; ++i)
        if (!std::isfinite(p.rotation.val[i])) return false;
    return std::isfinite(p.translation[0]) && std::isfinite(p.translation[1]) && std::isfinite(p.translation[2]);
}

struct Candidate {
    Refinement refined;
    PoseSeed seed;
};

// sqrt(area of the convex hull of the object points) / the target's side.
double spreadOf(const Correspondences& points) {
    std::vector<cv::Point2f> plane;
    plane.reserve(points.object.size());
    for (const auto& p : points.object)
        plane.emplace_back(static_cast<float>(p.x), static_cast<float>(p.y));
    if (plane.size() < 3) return 0;
    std::vector<cv::Point2f> hull;
    cv::convexHull(plane, hull);
    const double area = cv::contourArea(hull);
    double side = points.extent_mm;
    if (!(side > 0)) {
        const cv::Rect2f box = cv::boundingRect(plane);
        side = std::max(box.width, box.height);
    }
    return side > 0 ? std::sqrt(std::max(0.0, area)) / side : 0;
}

} // namespace

RigidTransform RigidTransform::inverse() const {
    const cv::Matx33d rt = rotation.t();
    return {rt, -(rt * translation)};
}

RigidTransform RigidTransform::operator*(const RigidTransform& rhs) const {
    return {rotation * rhs.rotation, rotation * rhs.translation + translation};
}

EulerDeg eulerFromRotation(const cv::Matx33d& r) {
    EulerDeg e;
    e.pitch = std::asin(std::clamp(-r(2, 0), -1.0, 1.0)) * kDeg;
    if (std::abs(r(2, 0)) < 1 - 1e-12) {
        e.roll = std::atan2(r(2, 1), r(2, 2)) * kDeg;
        e.yaw = std::atan2(r(1, 0), r(0, 0)) * kDeg;
    } else { // gimbal lock: put the whole remaining rotation in yaw
        e.roll = 0;
        e.yaw = std::atan2(-r(0, 1), r(1, 1)) * kDeg;
    }
    return e;
}

cv::Matx33d rotationFromEuler(const EulerDeg& e) {
    const double cr = std::cos(e.roll / kDeg), sr = std::sin(e.roll / kDeg);
    const double cp = std::cos(e.pitch / kDeg), sp = std::sin(e.pitch / kDeg);
    const double cy = std::cos(e.yaw / kDeg), sy = std::sin(e.yaw / kDeg);
    const cv::Matx33d rx(1, 0, 0, 0, cr, -sr, 0, sr, cr);
    const cv::Matx33d ry(cp, 0, sp, 0, 1, 0, -sp, 0, cp);
    const cv::Matx33d rz(cy, -sy, 0, sy, cy, 0, 0, 0, 1);
    return rz * ry * rx;
}

double rotationAngleDeg(const cv::Matx33d& a, const cv::Matx33d& b) {
    // atan2 of sine and cosine: accurate for small angles too, where acos(cos) is not.
    const cv::Matx33d d = a.t() * b;
    const double s = 0.5 * std::sqrt(std::pow(d(2, 1) - d(1, 2), 2) + std::pow(d(0, 2) - d(2, 0), 2) +
                                     std::pow(d(1, 0) - d(0, 1), 2));
    const double c = (d(0, 0) + d(1, 1) + d(2, 2) - 1) / 2;
    return std::atan2(s, c) * kDeg;
}

std::string_view statusName(PoseStatus status) {
    switch (status) {
    case PoseStatus::Valid:
        return "valid";
    case PoseStatus::TooFewPoints:
        return "too_few_points";
    case PoseStatus::Degenerate:
        return "degenerate";
    case PoseStatus::BehindCamera:
        return "behind_camera";
    case PoseStatus::HighError:
        return "high_error";
    case PoseStatus::NotConverged:
        return "not_converged";
    case PoseStatus::Uncertain:
        return "uncertain";
    case PoseStatus::FewCorners:
        return "few_corners";
    case PoseStatus::Ambiguous:
        return "ambiguous";
    case PoseStatus::TrackDisagrees:
        return "track_disagrees";
    }
    return "unknown";
}

std::string_view seedName(PoseSeed seed) {
    switch (seed) {
    case PoseSeed::IppeBest:
        return "ippe";
    case PoseSeed::IppeSecond:
        return "ippe_second";
    case PoseSeed::Previous:
        return "previous";
    }
    return "unknown";
}

ValidityRule anySolvedPose() {
    ValidityRule r;
    r.max_position_sd_mm = r.max_rotation_sd_deg = r.max_ambiguity_deg = std::numeric_limits<double>::infinity();
    r.min_points = 4;
    r.min_spread = 0;
    return r;
}

PoseStatus validityStatus(const PoseEstimate& e, const ValidityRule& rule) {
    if (!(e.rms_px <= rule.max_rms_px)) return PoseStatus::HighError;
    if (e.points < rule.min_points || e.spread < rule.min_spread) return PoseStatus::FewCorners;
    if (e.ambiguous && e.alternative_angle_deg > rule.max_ambiguity_deg) return PoseStatus::Ambiguous;
    for (int i = 0; i < 3; ++i) {
        if (!(e.translation_sd[i] <= rule.max_position_sd_mm) || !(e.rotation_sd_deg[i] <= rule.max_rotation_sd_deg))
            return PoseStatus::Uncertain;
    }
    return PoseStatus::Valid;
}

Refinement refinePose(const Correspondences& points, const CameraIntrinsics& camera, const RigidTransform& start,
                      const PoseOptions& options) {
    Refinement out;
    out.pose = start;
    const std::size_t n = points.object.size();
    if (n < 3 || points.image.size() != n || !finite(start)) return out;
    const double k = options.huber_px;
    Projection r, rt; // at the current pose (with its Jacobian), at a trial step (pixels only)
    projectPose(points.object, camera, out.pose, true, r);
    Fit fit = evaluate(points, r, k);
    bool jacobian_current = true;
    double lambda = 1e-3;
    cv::Matx66d a;
    cv::Vec6d g;
    bool done = false;
    int it = 0;
    for (; it < options.max_iterations && !done; ++it) {
        if (!jacobian_current) {
            projectPose(points.object, camera, out.pose, true, r);
            jacobian_current = true;
        }
        normalEquations(points, r, k, a, g);
        // Damped steps until one lowers the cost (Marquardt's scaling by the diagonal).
        for (int tries = 0; tries < 12; ++tries) {
            cv::Matx66d damped = a;
            for (int d = 0; d < 6; ++d)
                damped(d, d) += lambda * std::max(a(d, d), 1e-12);
            cv::Vec6d dx;
            if (!cv::solve(damped, -g, dx, cv::DECOMP_CHOLESKY)) {
                lambda *= 10;
                continue;
            }
            const RigidTransform trial = step(out.pose, dx);
            projectPose(points.object, camera, trial, false, rt);
            const Fit ft = evaluate(points, rt, k);
            if (std::isfinite(ft.cost) && ft.cost <= fit.cost) {
                const double gain = fit.cost - ft.cost;
                out.pose = trial;
                std::swap(r.pixels, rt.pixels);
                jacobian_current = false;
                fit = ft;
                lambda = std::max(lambda / 10, 1e-9);
                // Converged: the step or the gain is negligible.
                if (cv::norm(dx) < 1e-10 * (1 + cv::norm(out.pose.translation)) || gain < 1e-9 * fit.cost + 1e-14)
                    done = true;
                break;
            }
            lambda *= 10;
            if (tries == 11) done = true; // no step lowers the cost: at a minimum
        }
    }
    out.iterations = it;
    out.rms_px = std::sqrt(fit.sq / static_cast<double>(n));
    out.max_error_px = fit.max;
    out.outliers = fit.outliers;
    out.converged = std::isfinite(fit.cost) && finite(out.pose);
    // Covariance from the weighted normal equations at the solution.
    if (!jacobian_current) projectPose(points.object, camera, out.pose, true, r);
    normalEquations(points, r, k, a, g);
    double wsq = 0;
    for (std::size_t i = 0; i < n; ++i) {
        const double e = cv::norm(r.pixels[i] - points.image[i]);
        wsq += huberWeight(e, k) * e * e;
    }
    const int dof = static_cast<int>(2 * n) - 6;
    if (dof > 0) {
        cv::Matx66d inv;
        if (cv::invert(a, inv, cv::DECOMP_CHOLESKY) != 0) out.covariance = inv * (wsq / dof);
    }
    return out;
}

PoseEstimate estimatePose(const Correspondences& points, const CameraIntrinsics& camera,
                          const std::optional<RigidTransform>& previous, const PoseOptions& options) {
    PoseEstimate est;
    est.points = static_cast<int>(points.object.size());
    if (points.object.size() < 4 || points.image.size() != points.object.size()) {
        est.status = PoseStatus::TooFewPoints;
        return est;
    }
    std::vector<cv::Mat> rvecs, tvecs;
    try {
        cv::solvePnPGeneric(points.object, points.image, camera.matrix, camera.distortion, rvecs, tvecs, false,
                            cv::SOLVEPNP_IPPE);
    } catch (const cv::Exception&) { rvecs.clear(); }
    if (rvecs.empty()) {
        est.status = PoseStatus::Degenerate;
        return est;
    }
    // Previous first: on a tie it wins (the paper's temporal seeding).
    std::vector<Candidate> cands;
    if (previous) cands.push_back({refinePose(points, camera, *previous, options), PoseSeed::Previous});
    for (std::size_t i = 0; i < rvecs.size() && i < 2; ++i) {
        RigidTransform start;
        start.rotation = rodrigues(cv::Vec3d(rvecs[i]));
        start.translation = cv::Vec3d(tvecs[i]);
        cands.push_back(
            {refinePose(points, camera, start, options), i == 0 ? PoseSeed::IppeBest : PoseSeed::IppeSecond});
    }
    std::erase_if(cands, [](const Candidate& c) {
        return !c.refined.converged || c.refined.pose.translation[2] <= 0 || !std::isfinite(c.refined.rms_px);
    });
    if (cands.empty()) {
        est.status = PoseStatus::NotConverged;
        return est;
    }
    double best_rms = std::numeric_limits<double>::infinity();
    for (const auto& c : cands)
        best_rms = std::min(best_rms, c.refined.rms_px);
    const double tie = best_rms * (1 + 1e-6) + 1e-12;
    const Candidate* best = nullptr;
    for (const auto& c : cands) {
        if (c.refined.rms_px <= tie) {
            best = &c;
            break;
        }
    }
    // The other branch: the best-fitting solution whose rotation differs from the best's.
    const Candidate* other = nullptr;
    for (const auto& c : cands) {
        if (rotationAngleDeg(c.refined.pose.rotation, best->refined.pose.rotation) < kSameBranchDeg) continue;
        if (!other || c.refined.rms_px < other->refined.rms_px * (1 - 1e-6) - 1e-12) other = &c;
    }
    const Candidate* chosen = best;
    if (other) {
        est.ambiguous = other->refined.rms_px <= options.ambiguity_ratio * best->refined.rms_px;
        if (est.ambiguous && previous &&
            rotationAngleDeg(other->refined.pose.rotation, previous->rotation) <
                rotationAngleDeg(best->refined.pose.rotation, previous->rotation)) {
            chosen = other;
        }
        const Candidate* alt = chosen == best ? other : best;
        est.alternative = alt->refined.pose;
        est.alternative_rms_px = alt->refined.rms_px;
        est.alternative_angle_deg = rotationAngleDeg(alt->refined.pose.rotation, chosen->refined.pose.rotation);
    }
    const Refinement& f = chosen->refined;
    est.camera_from_target = f.pose;
    est.euler = eulerFromRotation(f.pose.rotation);
    est.rms_px = f.rms_px;
    est.max_error_px = f.max_error_px;
    est.outliers = f.outliers;
    est.covariance = f.covariance;
    for (int i = 0; i < 3; ++i) {
        est.rotation_sd_deg[i] = std::sqrt(std::max(0.0, f.covariance(i, i))) * kDeg;
        est.translation_sd[i] = std::sqrt(std::max(0.0, f.covariance(i + 3, i + 3)));
    }
    est.seed = chosen->seed;
    est.iterations = f.iterations;
    est.spread = spreadOf(points);
    est.status = validityStatus(est, options.validity);
    return est;
}

} // namespace fima::pose
