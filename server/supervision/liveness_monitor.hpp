// Whether the reader is doing its job, for the systemd watchdog (docs/deploy.md, "The watchdog"):
// the service pings systemd only while this says alive, so a stalled capture thread or pipeline
// gets the process killed and restarted instead of serving stale registers for ever.
//
// Alive means all of:
// - the capture loop ran within `stall_limit` (it comes round at least every 200 ms, whether a
//   frame arrived, the grab timed out, the camera is missing and being retried, or a replay has
//   finished: it keeps coming round, so a thread that ended counts as stalled);
// - frames flow: while the reader says it reads (CaptureState::Reading, the Modbus ready bit),
//   the camera delivered a frame within `stall_limit`. A camera lost and retried (the Modbus
//   fault bit) or a replay finished on purpose (the Modbus finished bit) delivers none, visibly:
//   a restart would not help, so it is not a stall;
// - the pipeline made progress: it emitted a result within `stall_limit`, or it holds no frame
//   (nothing to do is not a stall: a missing camera leaves it empty).
// A stalled io_context (the thread that runs this check) stops the pings by itself.
// Thread-safety: thread-bound (the io_context's thread); the samples come from thread-safe sources.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "core/common/expected.hpp"

namespace fima::server {

// What the capture loop says of its camera (and the Modbus status word with it).
enum class CaptureState : std::uint8_t {
    Reading,  // the camera is open and delivers (ready): frames must flow
    Lost,     // the camera is lost or not open, retried every second (fault)
    Finished, // a replay without loop reached its end (finished): no more frames, on purpose
};

struct LivenessSample {
    std::chrono::steady_clock::time_point now;
    std::chrono::steady_clock::time_point capture_heartbeat; // the capture loop's last round
    CaptureState capture = CaptureState::Reading;
    // The camera's last frame (or when Reading began); a replay waiting for a frame's recorded
    // time counts as delivering.
    std::chrono::steady_clock::time_point last_frame;
    std::uint64_t emitted = 0; // results the pipeline emitted so far
    std::size_t pending = 0;   // frames waiting or in flight in the pipeline
};

struct LivenessVerdict {
    bool alive = true;
    std::string reason; // why not, for the log and the event log; empty when alive
};

class LivenessMonitor {
  public:
    // stall_limit: how long the capture loop may be silent, or the pipeline hold frames without
    // emitting one, before the reader counts as stalled. InvalidArgument unless positive.
    [[nodiscard]] static Expected<LivenessMonitor> create(std::chrono::milliseconds stall_limit);

    // The verdict for this sample; samples must come in time order.
    [[nodiscard]] LivenessVerdict check(const LivenessSample& sample);
    [[nodiscard]] std::chrono::milliseconds stallLimit() const { return stall_limit_; }

  private:
    explicit LivenessMonitor(std::chrono::milliseconds stall_limit) : stall_limit_(stall_limit) {}

    std::chrono::milliseconds stall_limit_;
    std::optional<std::uint64_t> last_emitted_;
    std::chrono::steady_clock::time_point last_progress_{};
};

} // namespace fima::server
