#include "core/pose/pose_stage.hpp"

#include <cstddef>

#include "core/pose/pattern_points.hpp"

namespace fima::pose {

bool PoseStage::disagrees(const RigidTransform& pose, const RigidTransform& predicted) const {
    return cv::norm(pose.translation - predicted.translation) > options_.tracks.max_disagreement_mm ||
           rotationAngleDeg(pose.rotation, predicted.rotation) > options_.tracks.max_disagreement_deg;
}

PoseStage::PoseStage(const PoseStageOptions& options)
    : options_(options), tracker_(options.tracker), tracks_(options.tracks) {}

void PoseStage::setLimits(const ValidityRule& rule, const DockingLimits& docking) {
    options_.tracker.pose.validity = rule;
    options_.docking = docking;
    tracker_.setPoseOptions(options_.tracker.pose);
}

void PoseStage::reset() {
    tracker_.reset();
    tracks_.reset();
}

std::vector<PatternPose> PoseStage::poseFrame(std::int64_t frame, detect::DetectionResult& detection,
                                              const CameraIntrinsics& camera, double size_mm,
                                              const std::optional<DockingGeometry>& docking) {
    const std::size_t read_here = detection.patterns.size(); // the detector's own reads come first
    for (auto& p : tracks_.continueTracks(frame, detection, camera, size_mm))
        detection.patterns.push_back(std::move(p));
    std::vector<PatternPose> out;
    out.reserve(detection.patterns.size());
    for (std::size_t i = 0; i < detection.patterns.size();) {
        const auto& p = detection.patterns[i];
        PatternPose pp;
        pp.payload = p.payload;
        const PatternTrack* track = tracks_.find(p.payload);
        std::optional<RigidTransform> predicted;
        if (track != nullptr && frame > track->pose_frame &&
            frame - track->pose_frame <= options_.tracks.max_gap_frames)
            predicted = predictPose(*track, frame, options_.tracks.max_gap_frames);
        pp.pose = tracker_.update(p.payload, frame, patternCorrespondences(p, size_mm), camera);
        if (pp.pose.valid() && predicted && disagrees(pp.pose.camera_from_target, *predicted)) {
            // The history and this frame part: the track ends either way. A tracked read stands on
            // the track, so it is no read at all; a read of its own stands alone.
            tracks_.end(p.payload);
            if (p.read_by == detect::ReadBy::Tracked) {
                pp.pose.status = PoseStatus::TrackDisagrees;
                tracker_.forget(p.payload);
            } else if (pp.pose.seed == PoseSeed::Previous) {
                // Seeded by the history it disagrees with: posed again from this frame alone.
                tracker_.forget(p.payload);
                pp.pose = tracker_.update(p.payload, frame, patternCorrespondences(p, size_mm), camera);
            }
        }
        if (pp.pose.valid()) {
            tracks_.update(frame, p, pp.pose.camera_from_target);
            if (docking) {
                pp.docking = dockingOutput(pp.pose, *docking);
                pp.docking_valid = withinLimits(*pp.docking, options_.docking);
            }
        } else if (i >= read_here) {
            // A tracked read stands on its pose agreeing with the track: without one it is none.
            detection.patterns.erase(detection.patterns.begin() + static_cast<std::ptrdiff_t>(i));
            continue;
        }
        out.push_back(std::move(pp));
        ++i;
    }
    return out;
}

} // namespace fima::pose
