// Pose of a planar marker in the camera frame: IPPE (Collins & Bartoli, "Infinitesimal Plane-Based
// Pose Estimation", IJCV 2014) gives both solutions of the planar ambiguity; Levenberg-Marquardt
// refines each on the reprojection error of every corner found (robust Huber weights, so that a
// corner an occluder pulled does not drag the pose), optionally seeded by the previous frame's pose
// (paper §3.1.3). The ambiguity is resolved explicitly and reported (docs/pose.md).
// Thread-safety: pure functions over value types; reentrant.
#pragma once

#include <array>
#include <optional>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

namespace fima::pose {

// Degrees in a radian.
inline constexpr double kDeg = 180.0 / CV_PI;

// A rigid transform: a point p of the source frame is R * p + t in the target frame (mm).
struct RigidTransform {
    cv::Matx33d rotation = cv::Matx33d::eye();
    cv::Vec3d translation{0, 0, 0};

    [[nodiscard]] cv::Vec3d apply(const cv::Vec3d& p) const { return rotation * p + translation; }
    [[nodiscard]] RigidTransform inverse() const;
    [[nodiscard]] RigidTransform operator*(const RigidTransform& rhs) const; // this after rhs
};

// Roll, pitch, yaw in degrees: R = Rz(yaw) * Ry(pitch) * Rx(roll) (intrinsic z-y'-x'').
struct EulerDeg {
    double roll = 0;
    double pitch = 0;
    double yaw = 0;
};
[[nodiscard]] EulerDeg eulerFromRotation(const cv::Matx33d& r);
[[nodiscard]] cv::Matx33d rotationFromEuler(const EulerDeg& e);
// Angle of the rotation a^T * b, degrees (0..180).
[[nodiscard]] double rotationAngleDeg(const cv::Matx33d& a, const cv::Matx33d& b);

// Pinhole intrinsics and OpenCV distortion coefficients (k1 k2 p1 p2 [k3 ...]; empty = none).
struct CameraIntrinsics {
    cv::Matx33d matrix{600, 0, 639.5, 0, 600, 359.5, 0, 0, 1};
    std::vector<double> distortion;
};

// Corners of a planar target (marker frame, mm, z = 0) and where they were seen (px, OpenCV
// pixel convention).
struct Correspondences {
    std::vector<cv::Point3d> object;
    std::vector<cv::Point2d> image;
    double extent_mm = 0; // side of the whole target, for the spread (0: the points' own extent)
};

// The validity rule (docs/pose.md "When a pose is valid"): a pose is reported valid only when its
// own evidence says it is right. Every limit must hold; the first that fails is the status.
// Defaults measured with `fima eval pose` (dark, noisy, worn and clean views, 100-250 mm) so that
// no valid pose was further than 5 mm or 3 degrees from the truth.
struct ValidityRule {
    // RMS reprojection error, px: above it the corners do not fit a flat pattern.
    double max_rms_px = 3.0;
    // Standard deviations of the pose from the LM covariance: the largest of the pattern position's
    // along the camera axes (mm), and of its rotation about them (degrees).
    double max_position_sd_mm = 0.75;
    double max_rotation_sd_deg = 0.75;
    // Corners used, and how much of the target they span: the square root of their convex hull's
    // area over the target's side (Correspondences::extent_mm). Two diagonal ArUco cells of a DAH
    // pattern span 0.8, one cell 0.45. The covariance of fewer than 8 corners (2 degrees of
    // freedom per corner beyond the pose's 6) rests on too few residuals to be believed.
    int min_points = 8;
    double min_spread = 0.5;
    // An ambiguous pose (both planar branches fit alike) whose other branch lies further than this
    // from it, degrees: the frame cannot tell which is right.
    double max_ambiguity_deg = 3.0;
};

// A rule that takes every solution whose corners fit (RMS within 3 px) and that has 4 of them: what
// the reader judged by before the rule. For measuring the estimator itself (bench/pose_bench.cpp)
// and for comparison (`fima eval pose --rule off`), never for serving.
[[nodiscard]] ValidityRule anySolvedPose();

struct PoseOptions {
    // Huber threshold of the corner residual, px: corners further off than this weigh less. Costs
    // nothing; buys robustness against an occluder-pulled corner. 0 = plain least squares.
    double huber_px = 1.0;
    int max_iterations = 30;
    // The two IPPE branches are "ambiguous" when the refined RMS of the worse is within this factor
    // of the better's; then the one nearest the previous pose is taken, if there is one.
    double ambiguity_ratio = 1.5;
    ValidityRule validity;
};

enum class PoseStatus {
    Valid,
    TooFewPoints,   // fewer than 4 correspondences
    Degenerate,     // IPPE found no solution (collinear points, zero area)
    BehindCamera,   // the solution puts the target behind the camera
    HighError,      // RMS reprojection error above ValidityRule::max_rms_px
    NotConverged,   // LM ended with a non-finite or growing error
    Uncertain,      // a standard deviation above ValidityRule's limits
    FewCorners,     // fewer corners than ValidityRule::min_points, or spanning less than min_spread
    Ambiguous,      // both planar branches fit alike and lie further apart than max_ambiguity_deg
    TrackDisagrees, // seeded by the previous frame, but this frame's own best solution lies elsewhere
};
[[nodiscard]] std::string_view statusName(PoseStatus status);
// The status's number on the wire (docs/protocol.md, docs/modbus.md): its position above, 0 valid.
[[nodiscard]] constexpr int statusCode(PoseStatus status) { return static_cast<int>(status); }

enum class PoseSeed { IppeBest, IppeSecond, Previous };
[[nodiscard]] std::string_view seedName(PoseSeed seed);

struct PoseEstimate {
    PoseStatus status = PoseStatus::TooFewPoints;
    RigidTransform camera_from_target; // target (marker) frame -> camera frame
    EulerDeg euler;                    // of camera_from_target.rotation
    double rms_px = 0;                 // RMS reprojection error over every corner used
    double max_error_px = 0;           // largest corner error
    int points = 0;                    // corners used
    double spread = 0;                 // sqrt(hull area of the corners used) / the target's side
    int outliers = 0;                  // corners beyond the Huber threshold
    // Standard deviations from the LM normal equations (sigma^2 (J^T W J)^-1, sigma from the
    // residuals): translation (mm) and rotation about the camera axes (degrees).
    cv::Vec3d translation_sd{0, 0, 0};
    cv::Vec3d rotation_sd_deg{0, 0, 0};
    cv::Matx66d covariance = cv::Matx66d::zeros(); // [rotation vector (rad), translation (mm)]
    // Planar ambiguity: both branches fit about equally well; `alternative_rms_px` is the RMS of
    // the branch not taken and `alternative_angle_deg` how far its rotation lies from the one taken.
    bool ambiguous = false;
    std::optional<RigidTransform> alternative; // the other branch's refined pose, where there is one
    double alternative_rms_px = 0;
    double alternative_angle_deg = 0;
    PoseSeed seed = PoseSeed::IppeBest;
    int iterations = 0;

    [[nodiscard]] bool valid() const { return status == PoseStatus::Valid; }
};

// The rule applied to what `e` reports (its status when the solution itself failed is not
// changed by this: call it on a solved estimate). The first limit that fails, in the order
// high_error, few_corners, ambiguous, uncertain; Valid when all hold.
[[nodiscard]] PoseStatus validityStatus(const PoseEstimate& e, const ValidityRule& rule);

// Estimates the target's pose from `points`. With `previous` (the last valid pose of the same
// target), LM also starts from it and, where the branches are ambiguous, the branch nearest it wins.
[[nodiscard]] PoseEstimate estimatePose(const Correspondences& points, const CameraIntrinsics& camera,
                                        const std::optional<RigidTransform>& previous = std::nullopt,
                                        const PoseOptions& options = {});

// Refines `start` by robust Levenberg-Marquardt on the reprojection error (exposed for tests).
struct Refinement {
    RigidTransform pose;
    double rms_px = 0;
    double max_error_px = 0;
    int outliers = 0;
    int iterations = 0;
    bool converged = false;
    cv::Matx66d covariance = cv::Matx66d::zeros();
};
[[nodiscard]] Refinement refinePose(const Correspondences& points, const CameraIntrinsics& camera,
                                    const RigidTransform& start, const PoseOptions& options = {});

} // namespace fima::pose
