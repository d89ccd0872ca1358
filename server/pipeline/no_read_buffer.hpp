// The no-read image buffer (what a DataMan calls its "no-read image buffer"): the last frames of
// each camera that gave no read or no valid pose, each with why and the detector's overlay data,
// for an integrator to see what the camera saw when reading failed (docs/server.md "No-read
// images", docs/http-api.md "No-read images").
//
// Which frames: a frame with no pattern read (FrameState::NoRead), or one read whose pose was
// tried (the camera has intrinsics) and is not valid. A read without intrinsics is all that
// camera can give, so it is no failure here (else an uncalibrated reader would fill the buffer).
// The run rule: consecutive failures of one camera with the same reason are a run; its first
// frame is kept, then at most one frame per `interval` of capture time (0: every frame), so that
// a run at 60 fps does not fill the buffer with near-identical frames in a third of a second. A
// read, or another reason, ends the run; a new run's first frame is kept unless the camera kept
// one less than a quarter interval before (a flickering read keeps at most four a second). Times are the frames'
// capture times: the rule is the same whatever the buffer's thread is doing. Bounds: per camera at most `frames` frames
// and `max_bytes` of images (the lossless PNG of the grey frame and a small JPEG thumbnail); the oldest go first. A
// frame whose images alone exceed `max_bytes` is not kept (counted). Kept by the recorder: with a `directory` (fima
// serve --record-dir's no-reads/ folder) each frame kept is also written there as <id>.png and <id>.json, and removed
// when it leaves the buffer, so the folder holds what the buffer holds and survives a restart (the buffer starts from
// it). A write that would leave less than `keep_free_bytes` free is not made (counted, with why).
//
// Threads: start() subscribes to the result bus with a small queue of its own (the bus drops its
// oldest when this thread is busy, never the pipeline's results) and one thread takes results
// from it, applies the rule and encodes the frames kept (PNG encoding never runs on the pipeline's
// threads). A result the queue lost is not seen: the run rule sees the frames it got.
// Thread-safety: thread-safe (offer, list, find, clear, setLimits, stats from any thread).
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/pipeline/result_bus.hpp"

namespace fima::server {

struct NoReadOptions {
    std::size_t frames = 20;                           // kept per camera (settings recordings.no_read_frames; 0: off)
    std::uint64_t max_bytes = std::uint64_t{24} << 20; // per camera, the images together
    std::chrono::milliseconds interval{1000}; // in a run, one frame per interval (recordings.no_read_interval_ms)
    int thumbnail_width = 192;                // px, the filmstrip's JPEG (never enlarged)
    // Where the frames kept are also written (created if missing; empty: memory only).
    std::filesystem::path directory;
    std::uint64_t keep_free_bytes = std::uint64_t{256} << 20; // as the recorder's (recordings.keep_free_mb)
    // The free bytes of the file system holding `folder` (statvfs's f_bavail by default; tests).
    std::function<std::optional<std::uint64_t>(const std::filesystem::path& folder)> free_bytes;
    // Every camera's name, camera 1 first (names a frame's camera in its JSON; may be empty).
    std::vector<std::string> cameras;
};

// Why a frame counts as a no-read: `reason` a short code (the run rule's key), `detail` in words.
struct NoReadReason {
    std::string reason; // "no_marker", "no_pattern", "pose_not_valid"
    std::string detail; // "2 ArUco and 0 Data Matrix found, no pattern read; white 180, contrast 25x noise"
};

// Null when `r` is no failure (a valid pose, or a read without intrinsics).
[[nodiscard]] std::optional<NoReadReason> noReadReason(const FrameResult& r);
// noReadReason's `reason` alone, without building its words (the metrics count it for every
// result): "no_marker", "no_pattern", "pose_not_valid", or empty when `r` is no failure.
[[nodiscard]] std::string_view noReadCode(const FrameResult& r);

// The run rule of one camera (above), alone: keep() says whether a failure with `reason` captured
// at `t` is kept, as the first of a run or by the interval; read() ends the run.
class NoReadRunRule {
  public:
    enum class Keep { No, FirstOfRun, Interval };
    [[nodiscard]] Keep keep(const std::string& reason, SteadyClock::time_point t, std::chrono::milliseconds interval);
    void read() { in_run_ = false; }

  private:
    bool in_run_ = false;
    bool kept_any_ = false; // last_kept_ is a kept frame's time
    std::string reason_;
    SteadyClock::time_point last_kept_{};
};

// NOLINTNEXTLINE(bugprone-exception-escape): json's destructor may allocate; bad_alloc there ends the process
struct NoReadFrame {
    std::uint64_t id = 0; // increasing, never reused in one folder (or one run without a folder)
    int camera = 1;
    std::uint64_t sequence = 0; // the frame's number in its stream
    std::int64_t wall_ns = 0;   // capture time, UTC nanoseconds
    std::string state;          // frameStateName: "no_read" or "read"
    NoReadReason why;
    bool first_of_run = false; // else kept by the interval within a run
    int width = 0;
    int height = 0;
    std::string png;       // the grey frame, lossless
    std::string thumbnail; // JPEG, thumbnail_width wide
    // frameResultJson plus "camera_number", "camera_name", "reason", "detail", "id", "image":
    // {width, height} and "found": {"arucos", "data_matrices"}: every sub-marker decoded (with
    // corners) whether or not it made a pattern, the overlay of a frame with no pattern.
    nlohmann::json result;
    [[nodiscard]] std::uint64_t bytes() const { return png.size() + thumbnail.size(); }
};
using NoReadPtr = std::shared_ptr<const NoReadFrame>;

struct NoReadStats {
    std::uint64_t seen = 0;           // results looked at
    std::uint64_t failures = 0;       // of them no read or no valid pose
    std::uint64_t kept = 0;           // frames kept
    std::uint64_t skipped_in_run = 0; // failures the run rule left out
    std::uint64_t too_large = 0;      // frames whose images alone exceed max_bytes
    std::uint64_t bus_dropped = 0;    // results the bus queue lost while this thread was busy
    std::uint64_t written = 0;        // frames written to the directory
    std::uint64_t write_failures = 0; // not written (last_error says why)
    std::uint64_t loaded = 0;         // frames taken from the directory at start
    std::string last_error;
};

class NoReadBuffer {
  public:
    // Takes up what `options.directory` holds (the newest that fit), and removes the rest there.
    explicit NoReadBuffer(NoReadOptions options);
    ~NoReadBuffer(); // stop()
    NoReadBuffer(const NoReadBuffer&) = delete;
    NoReadBuffer& operator=(const NoReadBuffer&) = delete;
    NoReadBuffer(NoReadBuffer&&) = delete;
    NoReadBuffer& operator=(NoReadBuffer&&) = delete;

    // The thread that feeds it from `bus` (which must outlive stop()); start/stop from one thread.
    void start(ResultBus& bus);
    void stop();
    // Waits until every result published so far has been offered (tests).
    void sync();

    // The rule, then (when kept) the frame encoded and kept; true when kept. The feeding thread's
    // step, public for tests.
    bool offer(const FrameResult& r);

    // Camera `camera`'s frames, newest first.
    [[nodiscard]] std::vector<NoReadPtr> list(int camera) const;
    // The frame `id`, or null when it is not (or no longer) kept.
    [[nodiscard]] NoReadPtr find(std::uint64_t id) const;
    // Removes camera `camera`'s frames (0: every camera's); how many.
    std::size_t clear(int camera);
    // The number kept per camera (0: off) and the run interval, from the next frame (settings
    // changed live); a smaller number removes the oldest at once.
    void setLimits(std::size_t frames, std::chrono::milliseconds interval);
    [[nodiscard]] NoReadOptions limits() const; // frames, max_bytes, interval and directory as set
    [[nodiscard]] std::uint64_t bytes(int camera) const;
    [[nodiscard]] NoReadStats stats() const;

  private:
    void run();
    void load(); // the directory's frames, at construction
    // Under mutex_: drops camera `camera`'s oldest beyond the limits; what left.
    std::vector<NoReadPtr> trimLocked(int camera);
    // On the disk: the frame written, or the files of frames removed (under disk_mutex_).
    void writeFrame(const NoReadFrame& f);
    void removeFiles(const std::vector<NoReadPtr>& gone);
    [[nodiscard]] std::optional<std::uint64_t> freeBytes() const;

    NoReadOptions options_;
    mutable std::mutex mutex_; // guards options_' frames and interval, frames_, rules_, next_id_, stats_
    std::condition_variable synced_;
    std::map<int, std::deque<NoReadPtr>> frames_; // per camera, oldest first
    std::map<int, NoReadRunRule> rules_;
    std::uint64_t next_id_ = 1;
    std::uint64_t fed_ = 0; // results the thread took from feed_ and offered (sync)
    NoReadStats stats_;
    std::mutex disk_mutex_; // one file operation at a time
    std::shared_ptr<Subscription> feed_;
    std::atomic<bool> stopping_{false};
    std::thread thread_;
};

} // namespace fima::server
