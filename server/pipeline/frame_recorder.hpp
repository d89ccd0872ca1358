// The recorder: a ring of the last N frames with their results, saved on demand or when reading
// stops (a no-read after reads), as a folder the replay source plays back through the same
// pipeline (docs/camera-and-light.md, "replay folder"):
//   frame-000000.png ...  the frames, lossless
//   frames.jsonl          one line a frame: {"file","time_ms", "result": frameResultJson(...)}
//   recording.json        why and when it was saved, how many frames
// A folder is written under a temporary name (.rec-...partial) and renamed when complete, so a
// crash never leaves a half recording that looks whole; the temporary folders a crash left are
// removed when the recorder starts. Folders are named rec-<sequence>-<UTC time>-<reason>: the
// sequence (8 digits, one more than the highest found at start) orders them, never the wall
// clock, which an NTP step or a board without a battery-backed clock can move back. The oldest go
// first when there are more than max_recordings, when together they take more than max_bytes, or
// when a save would leave less than keep_free_bytes free on their file system (shared with the
// store, which must never be the one that finds the disk full); a recording that cannot fit even
// then is not saved (a failure in stats(), with why). Folders named before sequences (rec-<UTC
// time>-...) count as older than every numbered one.
// A recording holds frames of one size per stream: when a stream's frames change size (a live
// change of the camera's resolution), its frames of the old size leave the ring.
//
// Threads: the recorder owns one thread that consumes its Subscription of the result bus and
// writes recordings (PNG encoding never runs on the pipeline's threads).
// Thread-safety: thread-safe.
#pragma once

#include <atomic>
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

#include "core/common/expected.hpp"
#include "server/pipeline/result_bus.hpp"

namespace fima::server {

struct RecorderOptions {
    std::filesystem::path directory;            // where recordings go (created if missing)
    std::size_t capacity = 120;                 // frames kept (1280x720 grey: ~0.9 MB each)
    bool save_on_no_read = false;               // save when a stream goes from reading to not reading
    std::chrono::seconds min_auto_interval{30}; // at most one automatic save per interval
    std::size_t max_recordings = 20;            // older ones are deleted
    // The space budget (docs/deploy.md): every recording together at most max_bytes (0: no limit),
    // and at least keep_free_bytes left free on the file system holding them after a save (and
    // while it is written: a save that would go below it stops and leaves nothing).
    std::uint64_t max_bytes = std::uint64_t{512} << 20;       // 20 recordings of ~25 MB
    std::uint64_t keep_free_bytes = std::uint64_t{256} << 20; // room for the store, its WAL and the log
    // The free bytes of the file system holding `folder` (statvfs's f_bavail by default; tests).
    std::function<std::optional<std::uint64_t>(const std::filesystem::path& folder)> free_bytes;
    // The camera's calibration file (fima-calibration/1), written as calibration.json into each
    // recording: a replay of it then gives the same poses (docs/server.md).
    std::optional<nlohmann::json> calibration;
    // The cameras recorded: one recorder per camera (each its own folder and calibration) when a
    // reader has several, since a replay plays one camera.
    CameraSet cameras = CameraSet::all();
};

struct RecorderStats {
    std::uint64_t frames_seen = 0;
    std::uint64_t recordings = 0;
    std::uint64_t failures = 0;         // saves not made (the reason in last_error)
    std::uint64_t pruned = 0;           // recordings deleted to stay within the budget
    std::uint64_t bytes = 0;            // what the recordings took after the last save (or at start)
    std::uint64_t partials_removed = 0; // temporary folders of an interrupted save, removed at start
    std::string last_path;
    std::string last_error;
};

class FrameRecorder {
  public:
    // Errors: no directory given, or it cannot be created.
    [[nodiscard]] static Expected<std::unique_ptr<FrameRecorder>> create(RecorderOptions options, ResultBus& bus);
    ~FrameRecorder();
    FrameRecorder(const FrameRecorder&) = delete;
    FrameRecorder& operator=(const FrameRecorder&) = delete;
    FrameRecorder(FrameRecorder&&) = delete;
    FrameRecorder& operator=(FrameRecorder&&) = delete;

    // Writes the frames held now (of every stream) and returns the folder. Blocks until written.
    [[nodiscard]] Expected<std::filesystem::path> save(const std::string& reason);
    // The calibration written into recordings from now on (the camera's new format, or a new
    // calibration activated while running).
    void setCalibration(std::optional<nlohmann::json> calibration);
    // Waits until every result published so far has been taken into the ring (tests).
    void sync();
    [[nodiscard]] RecorderStats stats() const;

  private:
    FrameRecorder(RecorderOptions options, std::shared_ptr<Subscription> subscription);
    void run();
    Expected<std::filesystem::path> write(const std::vector<ResultPtr>& frames, const std::string& reason);
    struct Recording {
        std::filesystem::path path;
        std::uint64_t sequence = 0; // 0: named before sequences
        std::uint64_t bytes = 0;
    };
    [[nodiscard]] std::vector<Recording> recordings() const; // oldest first
    [[nodiscard]] std::optional<std::uint64_t> freeBytes() const;
    // Deletes the oldest recordings (never `keep`) until at most `count` remain, they take at most
    // `bytes` (0: any), and `free_for` bytes fit above keep_free_bytes. Returns what is left.
    std::vector<Recording> prune(std::size_t count, std::uint64_t bytes, std::uint64_t free_for,
                                 const std::filesystem::path& keep = {});

    RecorderOptions options_;
    std::shared_ptr<Subscription> subscription_;
    mutable std::mutex mutex_;
    std::condition_variable synced_;
    std::deque<ResultPtr> ring_;
    std::map<std::string, bool, std::less<>> reading_; // per stream: was the last result a read?
    SteadyClock::time_point last_auto_{};
    RecorderStats stats_;
    std::mutex write_mutex_;          // one recording at a time
    std::uint64_t next_sequence_ = 1; // guarded by write_mutex_
    std::atomic<bool> stopping_{false};
    std::thread thread_;
};

} // namespace fima::server
