#include "server/service/housekeeping.hpp"

#include <map>
#include <utility>

#include "server/store/settings.hpp"

namespace fima::server {
namespace {

std::int64_t wallMs() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

EventLogEnd logEnd(const Store& store) {
    const auto end = store.eventLogEnd();
    return end ? *end : EventLogEnd{};
}

} // namespace

Housekeeping::Housekeeping(Store& store, std::string store_name, Clock::time_point started, Snapshot counts,
                           std::function<void()> fault_changed, Log log)
    : store_(store), store_name_(std::move(store_name)), started_(started), counts_(std::move(counts)),
      fault_changed_(std::move(fault_changed)), log_(std::move(log)), retention_(logEnd(store), wallMs(), started) {}

void Housekeeping::noteConditionAtStart() {
    if (const auto c = store_.condition(); c.health != StoreHealth::Ok && !store_.readOnly()) {
        store_fault_ = true; // published with the service's first flags, before any client connects
        store_problem_ = c.problem;
        log_(EventLevel::Error, "store", store_name_ + ": " + c.problem, true);
    }
}

void Housekeeping::setFault(bool fault) {
    if (store_fault_.exchange(fault) != fault && fault_changed_) fault_changed_();
}

void Housekeeping::flushCounters() {
    if (store_.readOnly()) return;
    const auto counts = counts_ ? counts_() : std::nullopt;
    if (!counts) return;
    if (store_.condition().health != StoreHealth::Ok) { // refused anyway; said by checkStore
        setFault(true);
        return;
    }
    const StreamStats& st = counts->stream;
    std::map<std::string, std::uint64_t> deltas{{"frames", st.emitted - flushed_.emitted},
                                                {"reads", st.reads - flushed_.reads},
                                                {"no_reads", st.no_reads - flushed_.no_reads},
                                                {"valid_poses", st.valid_poses - flushed_.valid_poses},
                                                {"dropped_frames", st.dropped - flushed_.dropped}};
    deltas["skipped_frames"] = counts->skipped_frames - flushed_skipped_frames_;
    // This run's seconds on the monotonic clock, and the run itself once: uptime_s and starts are
    // the totals of every run, as the other counters are.
    const auto up =
        static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::seconds>(Clock::now() - started_).count());
    deltas["uptime_s"] = up - flushed_uptime_s_;
    deltas["starts"] = start_counted_ ? 0 : 1;
    // On failure the counts stay unflushed and go with the next attempt.
    if (auto s = store_.addToCounters(deltas); !s) {
        log_(EventLevel::Warning, "store", "cannot write the counters: " + s.error().message, false);
        setFault(true); // the fault bit: "settings store unwritable"
        return;
    }
    flushed_ = st;
    flushed_skipped_frames_ = counts->skipped_frames;
    flushed_uptime_s_ = up;
    start_counted_ = true;
    if (store_fault_.load()) {
        setFault(false);
        log_(EventLevel::Info, "store", "the store is writable again", true);
    }
}

// A new problem sets the fault and is logged once; the fault clears with the next counters write
// that succeeds (at once when the problem ends).
void Housekeeping::checkStore() {
    if (store_.readOnly()) return;
    const StoreCondition c = store_.recheck();
    if (c.problem == store_problem_) return;
    store_problem_ = c.problem;
    if (!c.problem.empty()) {
        setFault(true);
        log_(EventLevel::Error, "store", store_name_ + ": " + c.problem, true);
        return;
    }
    flushCounters();
}

bool Housekeeping::pruneIfDue(Clock::time_point now) {
    if (store_.readOnly() || store_.condition().health != StoreHealth::Ok) return false;
    if (last_prune_ && now - *last_prune_ < std::chrono::hours(1)) return false;
    last_prune_ = now;
    prune();
    return true;
}

void Housekeeping::prune() {
    const auto end = store_.eventLogEnd();
    if (!end) return log_(EventLevel::Warning, "store", "event retention skipped: the store cannot be read", false);
    const auto days = store_.get(setting::kLogRetentionDays);
    const auto age = retention_.limit(Clock::now(), end->last_id, std::chrono::hours(24) * days);
    const auto r = store_.pruneEvents(age, store_.get(setting::kLogMaxRows));
    if (!r) return log_(EventLevel::Warning, "store", "event retention failed: " + r.error().message, false);
    if (r->deleted_by_age + r->deleted_by_count > 0) {
        log_(EventLevel::Info, "store",
             "event retention deleted " + std::to_string(r->deleted_by_age) + " events older than " +
                 "log.retention_days, " + std::to_string(r->deleted_by_count) + " beyond log.max_rows",
             false);
    }
}

} // namespace fima::server
