#include "core/pose/pattern_tracks.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/geometry/quad.hpp"
#include "core/marker/marker_ids.hpp"

namespace fima::pose {
namespace {

using detect::Corners;
using detect::DahCell;

std::vector<cv::Point2f> projectGrid(const std::array<cv::Point2f, 4>& grid, const RigidTransform& pose,
                                     const CameraIntrinsics& camera, double size_mm) {
    const double unit = size_mm / marker::dah::kGridUnits;
    std::vector<cv::Point3d> object;
    object.reserve(grid.size());
    for (const auto& g : grid)
        object.push_back(pose.apply(cv::Vec3d(g.x * unit, g.y * unit, 0.0)));
    std::vector<cv::Point2d> image;
    cv::projectPoints(object, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), camera.matrix, camera.distortion, image);
    std::vector<cv::Point2f> out;
    out.reserve(image.size());
    for (const auto& p : image)
        out.emplace_back(static_cast<float>(p.x), static_cast<float>(p.y));
    return out;
}

// Was this ArUco bound to a pattern the detector read in this frame?
bool boundToPattern(const detect::ArucoDetection& a, const std::vector<detect::PatternDetection>& patterns) {
    auto same = [&](const std::optional<detect::ArucoDetection>& b) {
        return b && b->id == a.id && cv::norm(b->corners[0] - a.corners[0]) < 0.5;
    };
    return std::any_of(patterns.begin(), patterns.end(),
                       [&](const auto& p) { return same(p.aruco_top_right) || same(p.aruco_bottom_left); });
}

// The one unbound ArUco with the id `id` where `predicted` says its cell is, if there is exactly one.
const detect::ArucoDetection* agreeing(const detect::DetectionResult& d, int id, const Corners& predicted,
                                       const TrackOptions& o) {
    const double side = geometry::quadMeanSide(predicted);
    const cv::Point2f centre = geometry::quadCentre(predicted);
    const double tolerance = std::max(o.min_px, o.centre_share * side);
    const detect::ArucoDetection* found = nullptr;
    int count = 0;
    for (const auto& a : d.arucos) {
        if (a.id != id || boundToPattern(a, d.patterns)) continue;
        if (cv::norm(geometry::quadCentre(a.corners) - centre) > tolerance) continue;
        const double ratio = geometry::quadMeanSide(a.corners) / std::max(side, 1e-9);
        if (ratio > o.side_ratio || ratio < 1.0 / o.side_ratio) continue;
        // Corner 0 must be the print's: nearer the predicted corner 0 than any other predicted corner.
        const auto nearest = std::min_element(predicted.begin(), predicted.end(), [&](const auto& p, const auto& q) {
            return cv::norm(a.corners[0] - p) < cv::norm(a.corners[0] - q);
        });
        if (nearest != predicted.begin()) continue;
        found = &a;
        ++count;
    }
    return count == 1 ? found : nullptr;
}

} // namespace

RigidTransform predictPose(const PatternTrack& track, std::int64_t frame, std::int64_t max_gap_frames) {
    if (!track.previous || track.pose_frame <= track.previous_frame ||
        track.pose_frame - track.previous_frame > max_gap_frames || frame <= track.pose_frame) {
        return track.pose;
    }
    const double ahead =
        static_cast<double>(frame - track.pose_frame) / static_cast<double>(track.pose_frame - track.previous_frame);
    // Per frame step: pose = step * previous; extrapolated: step^ahead * pose.
    const RigidTransform step = track.pose * track.previous->inverse();
    cv::Vec3d rvec;
    cv::Rodrigues(step.rotation, rvec);
    cv::Matx33d r;
    cv::Rodrigues(rvec * ahead, r);
    RigidTransform out;
    out.rotation = r * track.pose.rotation;
    // Translation of the pattern's centre moves linearly; the rotation turns about it.
    out.translation = track.pose.translation + (track.pose.translation - track.previous->translation) * ahead;
    return out;
}

Corners projectCell(DahCell cell, const RigidTransform& camera_from_target, const CameraIntrinsics& camera,
                    double size_mm) {
    const auto pts = projectGrid(detect::dahCellCorners(cell), camera_from_target, camera, size_mm);
    return {pts[0], pts[1], pts[2], pts[3]};
}

std::optional<detect::PatternDetection> continueTrack(const detect::DetectionResult& detection,
                                                      const PatternTrack& track, std::int64_t frame,
                                                      const CameraIntrinsics& camera, double size_mm,
                                                      const TrackOptions& options) {
    if (!options.enabled || frame - track.read_frame > options.max_frames ||
        frame - track.pose_frame > options.max_gap_frames || frame <= track.pose_frame) {
        return std::nullopt;
    }
    for (const auto& p : detection.patterns)
        if (p.payload == track.payload) return std::nullopt; // read by the detector itself
    const RigidTransform predicted = predictPose(track, frame, options.max_gap_frames);
    if (predicted.translation[2] <= 0) return std::nullopt;
    const Corners tr = projectCell(DahCell::TopRight, predicted, camera, size_mm);
    const Corners bl = projectCell(DahCell::BottomLeft, predicted, camera, size_mm);
    const detect::ArucoDetection* a = agreeing(detection, track.id_top_right, tr, options);
    const detect::ArucoDetection* b = agreeing(detection, track.id_bottom_left, bl, options);
    if (a == nullptr && b == nullptr) return std::nullopt;

    detect::PatternDetection p;
    p.payload = track.payload;
    p.read_by = detect::ReadBy::Tracked;
    p.id_top_right = track.id_top_right;
    p.id_bottom_left = track.id_bottom_left;
    // The outer corners through the layout homography of what was seen.
    std::vector<cv::Point2f> grid, image;
    auto add = [&](const detect::ArucoDetection* m, DahCell cell, std::optional<detect::ArucoDetection>& slot,
                   std::uint8_t bit) {
        if (m == nullptr) return;
        slot = *m;
        p.found |= bit;
        const auto g = detect::dahCellCorners(cell);
        grid.insert(grid.end(), g.begin(), g.end());
        image.insert(image.end(), m->corners.begin(), m->corners.end());
    };
    add(a, DahCell::TopRight, p.aruco_top_right, detect::kTopRightAruco);
    add(b, DahCell::BottomLeft, p.aruco_bottom_left, detect::kBottomLeftAruco);
    const cv::Mat h = cv::findHomography(grid, image, 0);
    if (h.empty()) return std::nullopt;
    const auto outer_grid = detect::dahOuterCorners();
    std::vector<cv::Point2f> outer;
    cv::perspectiveTransform(std::vector<cv::Point2f>(outer_grid.begin(), outer_grid.end()), outer, h);
    std::vector<cv::Point2f> fitted;
    cv::perspectiveTransform(grid, fitted, h);
    double sq = 0;
    for (std::size_t i = 0; i < grid.size(); ++i)
        sq += std::pow(cv::norm(fitted[i] - image[i]), 2);
    p.layout_rms_px = std::sqrt(sq / static_cast<double>(grid.size()));
    for (std::size_t i = 0; i < 4; ++i)
        p.outer[i] = outer[i];
    return p;
}

std::vector<detect::PatternDetection> PatternTracks::continueTracks(std::int64_t frame,
                                                                    const detect::DetectionResult& detection,
                                                                    const CameraIntrinsics& camera, double size_mm) {
    std::vector<detect::PatternDetection> out;
    if (frame < last_frame_) tracks_.clear();
    last_frame_ = frame;
    std::erase_if(tracks_, [&](const auto& kv) {
        if (frame - kv.second.pose_frame > options_.max_gap_frames) return true;
        // Another print read where this track is predicted: the print was swapped.
        const RigidTransform predicted = predictPose(kv.second, frame, options_.max_gap_frames);
        if (predicted.translation[2] <= 0) return true;
        const auto centre = projectGrid({cv::Point2f(0, 0), cv::Point2f(0, 0), cv::Point2f(0, 0), cv::Point2f(0, 0)},
                                        predicted, camera, size_mm)[0];
        return std::any_of(detection.patterns.begin(), detection.patterns.end(), [&](const auto& p) {
            return p.payload != kv.second.payload &&
                   cv::pointPolygonTest(std::vector<cv::Point2f>(p.outer.begin(), p.outer.end()), centre, false) >= 0;
        });
    });
    if (!options_.enabled) return out;
    for (const auto& [payload, track] : tracks_)
        if (auto p = continueTrack(detection, track, frame, camera, size_mm, options_)) out.push_back(std::move(*p));
    return out;
}

void PatternTracks::update(std::int64_t frame, const detect::PatternDetection& pattern,
                           const RigidTransform& camera_from_target) {
    const auto it = tracks_.find(pattern.payload);
    if (it == tracks_.end()) {
        if (pattern.read_by == detect::ReadBy::Tracked) return; // tracks start from a read of their own
        const auto ids = marker::markerIds(pattern.payload, static_cast<int>(options_.id_count));
        if (!ids) return;
        PatternTrack t;
        t.payload = pattern.payload;
        t.id_top_right = ids->top_right;
        t.id_bottom_left = ids->bottom_left;
        t.pose = camera_from_target;
        t.pose_frame = t.read_frame = frame;
        tracks_.emplace(pattern.payload, std::move(t));
        return;
    }
    PatternTrack& t = it->second;
    if (frame <= t.pose_frame) return; // once per frame
    t.previous = t.pose;
    t.previous_frame = t.pose_frame;
    t.pose = camera_from_target;
    t.pose_frame = frame;
    if (pattern.read_by != detect::ReadBy::Tracked) t.read_frame = frame;
}

} // namespace fima::pose

namespace fima::pose {

const PatternTrack* PatternTracks::find(std::string_view payload) const {
    const auto it = tracks_.find(payload);
    return it == tracks_.end() ? nullptr : &it->second;
}

void PatternTracks::end(std::string_view payload) {
    if (const auto it = tracks_.find(payload); it != tracks_.end()) tracks_.erase(it);
}

} // namespace fima::pose
