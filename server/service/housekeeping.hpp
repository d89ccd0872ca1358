// The running service's bookkeeping on its store (docs/store.md §5, §6, §9):
//   - the counters: the pipeline's counts since the last flush added to the store's, every
//     counters.flush_interval_s and at stop (a crash loses at most one interval);
//   - the event log's retention: log.retention_days and log.max_rows, at start and hourly, with
//     ages counted on clocks a step of the system clock cannot move (EventRetentionClock);
//   - the store's condition, every second: its file removed or replaced, a degraded store opened
//     normally again. A problem, or a counters write that fails, sets the store fault (the Modbus
//     fault bit and /api/status's store state), told through `fault_changed` and logged once per
//     change; the next counters write that succeeds clears it.
// Threads: every function but storeFault() on the caller's (the service's io thread);
// storeFault() from any thread.
// Thread-safety: thread-bound, but for storeFault().
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "server/pipeline/frame_pipeline.hpp"
#include "server/store/event_retention.hpp"
#include "server/store/store.hpp"

namespace fima::server {

class Housekeeping {
  public:
    using Clock = std::chrono::steady_clock;
    // What the pipeline has counted in this run (none: nothing to flush yet).
    struct Counts {
        StreamStats stream;
        std::uint64_t skipped_frames = 0; // camera frames skipped as corrupt
    };
    using Snapshot = std::function<std::optional<Counts>()>;
    // A line for the log (`keep`: also an event in the store's event log).
    using Log = std::function<void(EventLevel, const std::string& source, const std::string& message, bool keep)>;

    // Made when the store opens, before this run appends an event (the retention clock starts from
    // the log's end then). `store_name` names the store in the log (its path).
    Housekeeping(Store& store, std::string store_name, Clock::time_point started, Snapshot counts,
                 std::function<void()> fault_changed, Log log);

    // At start: a store that opened degraded (a full disk: read-only until there is room) is the
    // store fault from the first flags on, logged (fault_changed is not called: nothing is
    // published yet).
    void noteConditionAtStart();

    void flushCounters();
    void checkStore();
    // The retention when an hour has passed since the last (or none ran yet): true when it ran.
    bool pruneIfDue(Clock::time_point now);

    [[nodiscard]] bool storeFault() const { return store_fault_.load(); }

  private:
    void prune();
    void setFault(bool fault);

    Store& store_;
    const std::string store_name_;
    const Clock::time_point started_;
    Snapshot counts_;
    std::function<void()> fault_changed_;
    Log log_;
    EventRetentionClock retention_;
    std::optional<Clock::time_point> last_prune_;
    std::atomic<bool> store_fault_{false};
    std::string store_problem_; // the store's condition last logged
    StreamStats flushed_{};     // the pipeline's counts already in the store's counters
    std::uint64_t flushed_skipped_frames_ = 0;
    std::uint64_t flushed_uptime_s_ = 0; // this run's seconds already in uptime_s
    bool start_counted_ = false;         // this run is in the counter starts
};

} // namespace fima::server
