// The recorder: a ring of the last N frames with their results, saved on demand or when reading
// stops (a no-read after reads), as a folder the replay source plays back through the same
// pipeline (docs/camera-and-light.md, "replay folder"):
//   frame-000000.png ...  the frames, lossless
//   frames.jsonl          one line a frame: {"file","time_ms", "result": frameResultJson(...)}
//   recording.json        why and when it was saved, how many frames
// A folder is written under a temporary name and renamed when complete, so a crash never leaves a
// half recording that looks whole; the oldest recordings beyond max_recordings are deleted.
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
    // The camera's calibration file (fima-calibration/1), written as calibration.json into each
    // recording: a replay of it then gives the same poses (docs/server.md).
    std::optional<nlohmann::json> calibration;
};

struct RecorderStats {
    std::uint64_t frames_seen = 0;
    std::uint64_t recordings = 0;
    std::uint64_t failures = 0;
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
    void prune();

    RecorderOptions options_;
    std::shared_ptr<Subscription> subscription_;
    mutable std::mutex mutex_;
    std::condition_variable synced_;
    std::deque<ResultPtr> ring_;
    std::map<std::string, bool, std::less<>> reading_; // per stream: was the last result a read?
    SteadyClock::time_point last_auto_{};
    RecorderStats stats_;
    std::mutex write_mutex_; // one recording at a time
    std::atomic<bool> stopping_{false};
    std::thread thread_;
};

} // namespace fima::server
