// The frame pipeline (paper §3.2): a pool of detection workers that detect frames in parallel and
// still emit results in frame order, one ordered stream per camera.
//
//   submit(frame) -> [waiting queue, bounded per stream] -> worker: detect (parallel)
//                 -> [reorder buffer] -> in order: pose tracking, docking -> ResultSink
//
// - Frame k+1 may be detected while frame k still is; results leave each stream in frame order.
// - Bounded: when a stream's waiting queue is full, its oldest waiting frame is dropped and
//   counted; memory never grows with load. A dropped frame leaves a gap in the sequence numbers.
// - Fair: a free worker takes a frame of the stream served longest ago (round robin over the
//   streams with a frame waiting), so an overloaded reader shares its workers evenly among cameras.
// - Pose tracking (which uses the previous frame's pose) and the tracked read (which continues a
//   pattern read earlier through frames that show only part of it) run in order, on whichever
//   thread completes the next frame in order, never two at once for one stream.
// - Latency (capture to emission), detection time and rates are measured continuously.
//
// Threads: the pipeline owns its workers (started by the constructor, joined by stop() or the
// destructor). submit() and the other public functions may be called from any thread.
// Thread-safety: thread-safe.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/detect/detector_options.hpp"
#include "core/pose/docking.hpp"
#include "core/pose/pose_stage.hpp"
#include "server/pipeline/frame_result.hpp"
#include "server/pipeline/rolling_stats.hpp"

namespace fima::server {

// How a stream turns detections into poses; may change while running (a new calibration).
struct PoseConfig {
    std::optional<pose::CameraIntrinsics> camera; // no pose without it
    // The image size `camera` was made for (a calibration's image_size); empty: any. A frame of
    // another size is posed without intrinsics (no pose, no tracked read): after a live change of
    // the camera's resolution, frames of the new size never get a pose from the old calibration.
    std::optional<cv::Size> image_size;
    double pattern_size_mm = 50;
    pose::TrackerOptions tracker;
    // The tracked read (core/pose/pattern_tracks.hpp); needs `camera`. Set at addStream (its
    // id_count is the detector's).
    pose::TrackOptions tracks;
    std::optional<pose::DockingGeometry> docking;
    pose::DockingLimits docking_limits; // when the docking output is valid
    // tracker.pose.validity and docking_limits apply from the next frame emitted (setPoseConfig);
    // the rest of tracker and tracks is taken at addStream.
};

struct StreamConfig {
    std::string name;               // the camera's name (FrameResult::stream)
    int camera_number = 1;          // its number, 1.. (FrameResult::camera_number)
    std::size_t queue_capacity = 2; // frames waiting for a worker; more only adds latency
    PoseConfig pose;
};

struct PipelineOptions {
    int workers = 0; // 0: one per core
    detect::DetectorOptions detector;
};

struct StreamStats {
    std::uint64_t submitted = 0;
    std::uint64_t dropped = 0; // waiting frames dropped because the queue was full (or at stop)
    std::uint64_t emitted = 0;
    std::uint64_t no_reads = 0;
    std::uint64_t reads = 0;       // frames with a pattern read (with or without a valid pose)
    std::uint64_t valid_poses = 0; // frames with a valid pose
    std::size_t waiting = 0;
    std::size_t in_flight = 0; // being detected, or waiting for an earlier frame to be emitted
    double input_fps = 0;
    double output_fps = 0;
    double latency_ms_p50 = 0;
    double latency_ms_p99 = 0;
    double detect_ms_p50 = 0;
    double detect_ms_p99 = 0;
};

class FramePipeline {
  public:
    using StreamId = std::size_t;
    // The detection step; by default each worker runs its own detect::Detector (buffers kept
    // from frame to frame). Tests inject delays through it.
    using DetectFn = std::function<detect::DetectionResult(const cv::Mat&, const detect::DetectorOptions&)>;

    FramePipeline(PipelineOptions options, ResultSink& sink, DetectFn detect = {});
    ~FramePipeline();
    FramePipeline(const FramePipeline&) = delete;
    FramePipeline& operator=(const FramePipeline&) = delete;
    FramePipeline(FramePipeline&&) = delete;
    FramePipeline& operator=(FramePipeline&&) = delete;

    [[nodiscard]] StreamId addStream(StreamConfig config);
    void setPoseConfig(StreamId stream, PoseConfig config);
    // The marker registry of the ids+registry read (DetectorOptions::registry), replaced while
    // running: each worker takes it up before its next frame. Null turns that read off.
    void setRegistry(std::shared_ptr<const detect::MarkerRegistry> registry);

    // Hands a frame to the pipeline; never blocks on detection. Returns the sequence number
    // given to the frame, or nothing once the pipeline is stopped or the stream id is unknown.
    std::optional<std::uint64_t> submit(StreamId stream, Frame frame);

    // Stops: frames being detected finish and are emitted, waiting ones are dropped (counted).
    // Idempotent; the destructor calls it.
    void stop();

    // Blocks until every frame submitted so far has been emitted or dropped (tests, replay).
    void drain();

    [[nodiscard]] StreamStats stats(StreamId stream) const;
    [[nodiscard]] int workerCount() const { return static_cast<int>(workers_.size()); }

  private:
    struct Waiting {
        std::uint64_t sequence;
        Frame frame;
        SteadyClock::time_point submitted;
    };
    struct Done {
        std::shared_ptr<FrameResult> result; // null: the frame was dropped
    };
    struct Stream {
        StreamConfig config;
        std::deque<Waiting> waiting;
        std::map<std::uint64_t, Done> ready; // completed, waiting for earlier frames
        std::uint64_t next_sequence = 0;
        std::uint64_t next_emit = 0;
        bool emitting = false;
        std::size_t in_flight = 0;
        std::uint64_t last_served = 0; // dispatched_ when a worker last took this stream's frame
        pose::PoseStage poser;         // touched only by the thread emitting (emitting == true)
        StreamStats counts;
        RollingStats input{1024}, output{1024}, latency{1024}, detect_time{1024};
    };

    void workerLoop();
    // Records `done` for `sequence` and, unless another thread is emitting for this stream,
    // emits every result that is next in order. Called with `lock` held; returns with it held.
    void complete(Stream& s, std::uint64_t sequence, Done done, std::unique_lock<std::mutex>& lock);
    void finishInOrder(Stream& s, FrameResult& r, const PoseConfig& pose);

    PipelineOptions options_;
    std::uint64_t registry_generation_ = 0; // counts setRegistry() calls; guarded by mutex_
    std::uint64_t dispatched_ = 0;          // frames handed to workers; guarded by mutex_
    ResultSink& sink_;
    DetectFn detect_;
    mutable std::mutex mutex_;
    std::condition_variable work_cv_;
    std::condition_variable drained_cv_;
    std::vector<std::unique_ptr<Stream>> streams_;
    bool stopping_ = false;
    std::vector<std::thread> workers_;
};

} // namespace fima::server
