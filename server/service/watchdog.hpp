// The service's side of systemd's watchdog (docs/deploy.md §2.2): from the unit's WatchdogSec, a
// stall limit (half the timeout, at most 10 s) and a check period (a quarter, at most 1 s); at
// each check, a ping while a LivenessMonitor for each camera says its capture loop and its
// pipeline stream make progress, none once one says they do not (systemd then restarts the
// service). Each change of
// the verdict is logged once, and a ping that cannot be sent once per run of failures. The timer
// that calls tick() is the caller's (the service's io_context).
// Threads: tick() on the caller's; `sample` and `ping` are called on it.
// Thread-safety: thread-bound.
#pragma once

#include <chrono>
#include <functional>
#include <string>
#include <vector>

#include "server/store/store.hpp"
#include "server/supervision/liveness_monitor.hpp"

namespace fima::server {

struct WatchdogTiming {
    std::chrono::milliseconds stall_limit{0}; // progress older than this is a stall
    std::chrono::milliseconds tick{0};        // how often tick() is called
};
// The timing for systemd's watchdog timeout (WATCHDOG_USEC): with WatchdogSec=20s the pings stop
// 10 s into a stall and systemd kills the process 20 s after the last one.
[[nodiscard]] WatchdogTiming watchdogTiming(std::chrono::microseconds timeout);

class Watchdog {
  public:
    using Sample = std::function<std::vector<LivenessSample>()>; // one per camera, in camera order
    using Ping = std::function<bool()>;                          // WATCHDOG=1 sent?
    // `keep`: also an event in the store's event log (a change of the verdict); else the log only.
    using Log = std::function<void(EventLevel, const std::string& message, bool keep)>;

    Watchdog(LivenessMonitor monitor, Sample sample, Ping ping, Log log);

    // One check: pings when alive; the verdict, true when alive.
    bool tick();

  private:
    LivenessMonitor monitor_;              // as made; copied for each camera
    std::vector<LivenessMonitor> cameras_; // one per sample, made at its first
    Sample sample_;
    Ping ping_;
    Log log_;
    bool alive_ = true;        // the last verdict, to log each change once
    bool ping_failed_ = false; // the last ping could not be sent
};

} // namespace fima::server
