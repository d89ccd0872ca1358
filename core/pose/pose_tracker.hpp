// Temporal seeding (paper §3.1.3): the last valid pose of each pattern seeds the next frame's
// refinement and decides the planar ambiguity, so a pattern seen face-on does not flip between the
// two IPPE branches from frame to frame.
// Thread-safety: thread-bound. Feed it frames in capture order (the pipeline's ordered stage).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>

#include "core/pose/pose.hpp"

namespace fima::pose {

struct TrackerOptions {
    PoseOptions pose;
    // A previous pose older than this many frames no longer seeds (the pattern may have moved far).
    std::int64_t max_gap_frames = 15;
    // Patterns not seen for this many frames are forgotten (bounds the memory).
    std::int64_t forget_after_frames = 600;
};

class PoseTracker {
  public:
    explicit PoseTracker(const TrackerOptions& options = {}) : options_(options) {}

    // Estimates the pose of target `key` (e.g. a pattern's payload) in frame `frame_index`
    // (increasing). A frame index that goes backwards resets the tracker (a new sequence).
    [[nodiscard]] PoseEstimate update(const std::string& key, std::int64_t frame_index, const Correspondences& points,
                                      const CameraIntrinsics& camera);

    // The last valid pose of `key`, if it is recent enough to seed frame `frame_index`.
    [[nodiscard]] std::optional<RigidTransform> seedFor(const std::string& key, std::int64_t frame_index) const;

    // The estimation's options from the next update on (the validity rule changed live).
    void setPoseOptions(const PoseOptions& options) { options_.pose = options; }
    // Forgets `key`'s last pose: its next frame is posed without a seed.
    void forget(const std::string& key) { tracks_.erase(key); }
    void reset() { tracks_.clear(); }
    [[nodiscard]] std::size_t size() const { return tracks_.size(); }

  private:
    struct Track {
        RigidTransform pose;
        std::int64_t frame = 0;
    };
    TrackerOptions options_;
    std::map<std::string, Track, std::less<>> tracks_;
    std::int64_t last_frame_ = -1;
};

} // namespace fima::pose
