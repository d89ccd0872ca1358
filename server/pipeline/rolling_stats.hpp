// Rolling measures of a stream of events: rate over a time window and percentiles of the last N
// samples (latency, detection time). Fixed memory: it never grows with load.
// Thread-safety: thread-bound; the pipeline guards it with its own mutex.
#pragma once

#include <cstddef>
#include <vector>

#include "server/camera/frame.hpp"

namespace fima::server {

class RollingStats {
  public:
    explicit RollingStats(std::size_t capacity = 1024, std::chrono::milliseconds rate_window = std::chrono::seconds(2));

    void add(double value, SteadyClock::time_point when);
    // The p-quantile (0..1) of the samples kept, by nearest rank; 0 when empty.
    [[nodiscard]] double percentile(double p) const;
    // Events per second over the last `rate_window`, measured at `now`.
    [[nodiscard]] double ratePerSecond(SteadyClock::time_point now) const;
    [[nodiscard]] std::size_t size() const { return count_; }

  private:
    struct Sample {
        double value = 0;
        SteadyClock::time_point when;
    };
    std::vector<Sample> ring_;
    std::size_t next_ = 0;
    std::size_t count_ = 0;
    std::chrono::milliseconds window_;
    mutable std::vector<double> scratch_; // reused by percentile()
};

} // namespace fima::server
