// Whether a live change of a camera's settings hurt reading (docs/http-api.md "Settings"): the
// read rate over the ~10 s before a change of camera.* settings against the ~10 s after it. A
// resolution halved can drop a reader from 100% to 27% reads without any error: the plant engineer
// is told, with the values to go back to.
//
// readRateFell is the rule alone (a pure function); ReadRateHistory keeps a camera's cumulative
// counts with their times; ReadRateWatch is the per-camera state the service feeds (its counters
// every second, each change) and the web API reads (the warnings). Times are passed in, so that
// every part is tested without waiting.
// Thread-safety: readRateFell and readRateText are reentrant; ReadRateHistory is not thread-safe;
// ReadRateWatch is thread-safe (one mutex).
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/store/settings.hpp"

namespace fima::web {

// Frames of one camera with and without a read (the pipeline's counters, or their difference
// over a window).
struct ReadCounts {
    std::uint64_t reads = 0;
    std::uint64_t no_reads = 0;
    [[nodiscard]] std::uint64_t frames() const { return reads + no_reads; }
    [[nodiscard]] double rate() const {
        return frames() == 0 ? 0.0 : static_cast<double>(reads) / static_cast<double>(frames());
    }
};

struct ReadRateRule {
    // Fewer frames than this in either window says nothing (a camera at 1 fps, one just started).
    std::uint64_t min_frames = 20;
    // The rate must fall by at least this (0.15: from 100% to under 85%): the simulated scene's
    // rate moves by a few points from one 10 s to the next on its own.
    double min_drop = 0.15;
};

struct ReadRateDrop {
    double before = 0; // 0..1
    double after = 0;
};

// The drop when the rate `after` a change is lower than `before` by the rule's margin, each
// window holding enough frames; none otherwise (a rate that rose, or too few frames to tell).
[[nodiscard]] std::optional<ReadRateDrop> readRateFell(const ReadCounts& before, const ReadCounts& after,
                                                       const ReadRateRule& rule = {});

// "read rate fell from 100% to 27% after camera.width 640, camera.height 360".
[[nodiscard]] std::string readRateText(const ReadRateDrop& drop, const server::SettingMap& changed);

using RateClock = std::chrono::steady_clock;

// A camera's cumulative counts, sampled (every second), the last `keep` of them.
class ReadRateHistory {
  public:
    explicit ReadRateHistory(std::chrono::seconds keep = std::chrono::seconds(40)) : keep_(keep) {}
    // Counts that went down (the pipeline restarted) start the history again.
    void add(RateClock::time_point at, const ReadCounts& cumulative);
    // The frames counted from `from` to `to`: the samples nearest each (the last at or before
    // it; the first after `from` when none is older). None without two distinct samples.
    [[nodiscard]] std::optional<ReadCounts> between(RateClock::time_point from, RateClock::time_point to) const;
    [[nodiscard]] std::optional<RateClock::time_point> oldest() const;

  private:
    struct Sample {
        RateClock::time_point at;
        ReadCounts counts;
    };
    std::chrono::seconds keep_;
    std::deque<Sample> samples_;
};

// One warning, as GET /api/read-rate lists it: the camera, what fell, and the values that were
// stored before the change (the page's Revert stores them again).
struct ReadRateWarning {
    int camera = 1;
    std::int64_t time_ms = 0;
    ReadRateDrop drop;
    server::SettingMap changed;
    server::SettingMap previous;
    std::string text;
};
[[nodiscard]] nlohmann::json toJson(const ReadRateWarning& w);

class ReadRateWatch {
  public:
    explicit ReadRateWatch(int cameras, std::chrono::seconds window = std::chrono::seconds(10), ReadRateRule rule = {});
    // Every second, each camera's cumulative counts (camera 1..N).
    void sample(int camera, RateClock::time_point at, const ReadCounts& cumulative);
    // Camera `camera`'s camera.* settings changed from `previous` to `changed` at `at`: its rate
    // is compared once the window after it has passed. A new change of that camera replaces the
    // one being watched and its warning (the engineer acted).
    void changed(int camera, RateClock::time_point at, const server::SettingMap& previous,
                 const server::SettingMap& changed);
    // The checks due at `now`: the warnings they raise (each once; also kept for warnings()).
    // `wall_ms` stamps them.
    [[nodiscard]] std::vector<ReadRateWarning> poll(RateClock::time_point now, std::int64_t wall_ms);
    // The warnings standing: the last of each camera whose rate fell after its last change.
    [[nodiscard]] std::vector<ReadRateWarning> warnings() const;

  private:
    struct Watched {
        RateClock::time_point first; // the before window ends here
        RateClock::time_point last;  // the after window starts here
        server::SettingMap previous;
        server::SettingMap changed;
    };
    struct PerCamera {
        ReadRateHistory history;
        std::optional<Watched> watched;
        std::optional<ReadRateWarning> warning;
    };
    mutable std::mutex mutex_;
    std::chrono::seconds window_;
    ReadRateRule rule_;
    std::vector<PerCamera> cameras_;
};

// The camera.* keys among `values` (those whose change the watch compares).
[[nodiscard]] server::SettingMap cameraKeys(const server::SettingMap& values);

} // namespace fima::web
