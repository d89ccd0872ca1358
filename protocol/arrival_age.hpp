// How long a frame spent between the reader and this client beyond the quickest frame of the
// session: the reader stamps each RESULT (timing group) and HEARTBEAT with its monotonic send time;
// the difference between this machine's monotonic arrival time and it is the path delay plus a
// constant (the two clocks' origins). Its minimum over the session is the quickest path; a frame
// that sat in socket buffers (a client that paused) arrives that much later than the minimum.
// No synchronised clocks are needed. The minimum rises by 100 ppm of elapsed time (kDrift), so
// that the two crystals' relative drift does not accumulate; a drift the other way lowers it by
// itself. docs/protocol.md "Staleness".
// Thread-safety: a value type.
#pragma once

#include <algorithm>
#include <optional>

#include "protocol/reader_result.hpp"

namespace fima::protocol::stream {

class ArrivalDelay {
  public:
    // A frame sent at `sent_mono_ms` on the reader's clock arrived at `arrival_ms` on this
    // machine's monotonic clock: its delay beyond the quickest so far (>= 0 ms).
    double observe(MonotonicMs sent_mono_ms, double arrival_ms) {
        const double offset = arrival_ms - static_cast<double>(sent_mono_ms);
        if (!min_offset_) {
            min_offset_ = offset;
        } else {
            *min_offset_ += kDrift * std::max(0.0, arrival_ms - last_arrival_ms_);
            min_offset_ = std::min(*min_offset_, offset);
        }
        last_arrival_ms_ = arrival_ms;
        return offset - *min_offset_;
    }
    void reset() { *this = ArrivalDelay(); }

    static constexpr double kDrift = 1e-4;

  private:
    std::optional<double> min_offset_;
    double last_arrival_ms_ = 0;
};

} // namespace fima::protocol::stream
