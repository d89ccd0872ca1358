// The `tracked` read path (docs/detector.md, "Read paths"): once a pattern is read, later frames of
// the same sequence in which only some of its sub-markers are seen (an arm, a cable or a label
// over both Data Matrix regions; one ArUco behind a tool) continue it, where what is seen agrees
// with the track:
//   - each ArUco taken has the id its cell must carry (from the track's payload) and is not part
//     of a pattern the detector read in this frame;
//   - it lies where the track predicts that cell (the last two poses extrapolated at constant
//     velocity to this frame): its centre within max(min_px, centre_share x the cell's predicted
//     side) of the prediction, its side within side_ratio of it, corner 0 where the print's is;
//   - the track was read by another path (dm+aruco, dmbox, ids+registry) at most max_frames ago
//     and its pose is at most max_gap_frames old: a track cannot live on tracked reads alone.
// Buys: frames with a valid pose through occlusions that leave one ArUco visible. Risks: a print
// swapped for another whose ArUco in the same cell has the same id (1 in K), put where the old
// one was predicted, within max_frames of the last read; a later read of the new print's Data
// Matrix ends the old track at once (tests/core/pose/test_pattern_tracks.cpp measures both).
// Thread-safety: PatternTracks is thread-bound (the pipeline's ordered stage); the free functions
// are reentrant.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/detect/dah/dah_layout.hpp"
#include "core/detect/detection.hpp"
#include "core/pose/pose.hpp"

namespace fima::pose {

struct TrackOptions {
    bool enabled = true;
    double min_px = 6.0;              // centre tolerance floor, px
    double centre_share = 0.35;       // centre tolerance as a share of the predicted cell side
    double side_ratio = 1.3;          // seen side / predicted side within [1 / ratio, ratio]
    std::int64_t max_frames = 120;    // frames since the last read of another path (2 s at 60 fps)
    std::int64_t max_gap_frames = 15; // frames since the last valid pose
    std::int64_t id_count = 2023;     // K of the ids (docs/dah-pattern.md §5)
    // A pose further than this from the track's prediction disagrees with it: a tracked read's pose
    // is then not valid, and a fresh read's ends the track (core/pose/pose_stage.hpp). More than a
    // docking AMR moves between two frames (20 mm: 300 mm/s at 15 Hz) or turns (5 degrees), so
    // that only a history gone wrong, a bumped camera or a moved print disagrees.
    double max_disagreement_mm = 20;
    double max_disagreement_deg = 5;
};

// One track: a pattern read earlier in the sequence.
struct PatternTrack {
    std::string payload;
    int id_top_right = -1, id_bottom_left = -1;
    RigidTransform pose;                    // camera_from_target at pose_frame
    std::optional<RigidTransform> previous; // at previous_frame, for the velocity
    std::int64_t pose_frame = 0, previous_frame = 0;
    std::int64_t read_frame = 0; // the last frame read by a path other than tracked
};

// The track's pose extrapolated to `frame` at constant velocity (the last pose where there is no
// previous one, or where it is more than max_gap_frames older).
[[nodiscard]] RigidTransform predictPose(const PatternTrack& track, std::int64_t frame, std::int64_t max_gap_frames);

// The image corners (px) of the cell's four corners under `camera_from_target`, for a pattern of
// side `size_mm` (distortion applied).
[[nodiscard]] detect::Corners projectCell(detect::DahCell cell, const RigidTransform& camera_from_target,
                                          const CameraIntrinsics& camera, double size_mm);

// The pattern `track` continues in `detection` (read_by Tracked, payload and ids of the track,
// the ArUco sub-markers that agree, outer corners through the layout), or nothing.
[[nodiscard]] std::optional<detect::PatternDetection> continueTrack(const detect::DetectionResult& detection,
                                                                    const PatternTrack& track, std::int64_t frame,
                                                                    const CameraIntrinsics& camera, double size_mm,
                                                                    const TrackOptions& options);

class PatternTracks {
  public:
    explicit PatternTracks(TrackOptions options = {}) : options_(options) {}

    // The patterns continued in frame `frame` (increasing; going back resets every track): one per
    // track that `detection` did not read itself and that agrees with what the frame shows. A
    // pattern of another payload that `detection` reads where a track is predicted ends that
    // track (the print was swapped).
    [[nodiscard]] std::vector<detect::PatternDetection> continueTracks(std::int64_t frame,
                                                                       const detect::DetectionResult& detection,
                                                                       const CameraIntrinsics& camera, double size_mm);
    // After the frame's poses: a pattern with a valid pose starts or moves its track (a tracked
    // one moves it without renewing read_frame).
    void update(std::int64_t frame, const detect::PatternDetection& pattern, const RigidTransform& camera_from_target);

    // The track of `payload`, or null.
    [[nodiscard]] const PatternTrack* find(std::string_view payload) const;
    // Ends the track of `payload` (the next valid pose of a read of its own starts a new one).
    void end(std::string_view payload);

    void reset() { tracks_.clear(); }
    [[nodiscard]] std::size_t size() const { return tracks_.size(); }
    [[nodiscard]] const TrackOptions& options() const { return options_; }

  private:
    TrackOptions options_;
    std::map<std::string, PatternTrack, std::less<>> tracks_;
    std::int64_t last_frame_ = -1;
};

} // namespace fima::pose
