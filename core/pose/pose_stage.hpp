// The ordered stage of a sequence of frames: what turns one frame's detections into poses, frame
// after frame, with the history that seeds them (PoseTracker), the tracked read that continues a
// pattern through occlusions (PatternTracks), and the validity rule every pose must pass
// (pose_validity.hpp) whether it was found fresh, seeded by the previous frame or tracked.
// The server's pipeline (server/pipeline/frame_pipeline.cpp), `fima detect --sequence` and the
// evaluations (eval/) run this same stage, so what they measure is what the reader serves.
// Thread-safety: thread-bound; feed it the frames of one camera in capture order.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/detect/detection.hpp"
#include "core/pose/docking.hpp"
#include "core/pose/pattern_tracks.hpp"
#include "core/pose/pose.hpp"
#include "core/pose/pose_tracker.hpp"

namespace fima::pose {

// The pose of one pattern of a frame.
struct PatternPose {
    std::string payload;
    PoseEstimate pose;
    std::optional<DockingOutput> docking; // where a docking geometry is set and the pose is valid
    // The docking output may be acted on: the pose is valid and the docking output's standard
    // deviations are within PoseStageOptions::docking.
    bool docking_valid = false;
};

struct PoseStageOptions {
    TrackerOptions tracker; // its `pose` holds the validity rule (PoseOptions::validity)
    TrackOptions tracks;    // also the disagreement limits between a track and a pose
    DockingLimits docking;
};

class PoseStage {
  public:
    explicit PoseStage(const PoseStageOptions& options = {});

    // The poses of frame `frame` (increasing; going back starts a new sequence). The tracked reads
    // of the frame are appended to `detection.patterns` first; a tracked read whose pose is not
    // valid is removed again (it stands on its pose agreeing with the track). Returns one
    // PatternPose per pattern of `detection.patterns` as it is afterwards, in the same order.
    // Every pose passes the same rule, fresh, seeded or tracked. A pattern's history cannot carry
    // a wrong pose on: a pose seeded by the previous frame is valid only on this frame's own
    // evidence; a tracked read whose pose lies further from its track's prediction than the
    // disagreement limits is not valid (track_disagrees) and ends the track; a read of the
    // pattern's own that disagrees with its track ends the track and the seed (the fresh pose
    // stands, judged alone).
    [[nodiscard]] std::vector<PatternPose> poseFrame(std::int64_t frame, detect::DetectionResult& detection,
                                                     const CameraIntrinsics& camera, double size_mm,
                                                     const std::optional<DockingGeometry>& docking = std::nullopt);

    // The validity rule and the docking limits from the next frame on (settings changed live);
    // the history is kept.
    void setLimits(const ValidityRule& rule, const DockingLimits& docking);

    void reset();
    [[nodiscard]] const PoseStageOptions& options() const { return options_; }

  private:
    [[nodiscard]] bool disagrees(const RigidTransform& pose, const RigidTransform& predicted) const;

    PoseStageOptions options_;
    PoseTracker tracker_;
    PatternTracks tracks_;
};

} // namespace fima::pose
