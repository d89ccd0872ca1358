#include "core/pose/pose_tracker.hpp"

namespace fima::pose {

std::optional<RigidTransform> PoseTracker::seedFor(const std::string& key, std::int64_t frame_index) const {
    const auto it = tracks_.find(key);
    if (it == tracks_.end() || frame_index - it->second.frame > options_.max_gap_frames ||
        frame_index <= it->second.frame) {
        return std::nullopt;
    }
    return it->second.pose;
}

PoseEstimate PoseTracker::update(const std::string& key, std::int64_t frame_index, const Correspondences& points,
                                 const CameraIntrinsics& camera) {
    if (frame_index < last_frame_) tracks_.clear();
    last_frame_ = frame_index;
    std::erase_if(tracks_,
                  [&](const auto& kv) { return frame_index - kv.second.frame > options_.forget_after_frames; });
    PoseEstimate est = estimatePose(points, camera, seedFor(key, frame_index), options_.pose);
    if (est.valid()) tracks_[key] = Track{est.camera_from_target, frame_index};
    return est;
}

} // namespace fima::pose
