// Whether the system's wall clock is synchronised, as the kernel says: the NTP state word that
// systemd-timesyncd and chrony keep through adjtimex(2) (what `timedatectl`'s "System clock
// synchronized" reads). The reader stamps captures with this clock, so the stream and Modbus say
// whether those times can be compared with another machine's (docs/protocol.md "Clocks").
// Thread-safety: the functions are reentrant; ClockSyncCache is thread-safe.
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>

#include "protocol/reader_result.hpp"

namespace fima::server {

// The kernel's answer as adjtimex(2) gives it: its status bits and its maximum error (us), or
// nothing when the call failed.
struct KernelClockState {
    int status = 0;        // STA_* bits
    long max_error_us = 0; // maxerror
    int state = 0;         // the call's return: TIME_OK .. TIME_ERROR
};

// The verdict on a kernel state: synchronised when STA_UNSYNC is clear, the state is not
// TIME_ERROR and the maximum error is below 16 s (the kernel's own "unsynchronised" bound); not
// synchronised otherwise; unknown without a state.
[[nodiscard]] protocol::ClockSync clockSyncOf(const std::optional<KernelClockState>& state);

// Reads the kernel's state now (one adjtimex(2) call that changes nothing: a few microseconds).
[[nodiscard]] std::optional<KernelClockState> kernelClockState();

// clockSyncOf(kernelClockState()), asked of the kernel again at most once a second: every RESULT
// and Modbus read carries it. Any thread may call current().
class ClockSyncCache {
  public:
    [[nodiscard]] protocol::ClockSync current();

  private:
    std::atomic<std::int64_t> checked_ns_{0}; // steady_clock, when value_ was read (0: never)
    std::atomic<std::uint8_t> value_{0};
};

} // namespace fima::server
