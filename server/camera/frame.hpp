// One camera frame as it travels through the pipeline.
// Thread-safety: a value type. The pixels are shared (cv::Mat reference counting) and never
// written after capture, so copies of a Frame may be read from any thread.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

namespace fima::server {

using SteadyClock = std::chrono::steady_clock;

struct Frame {
    std::string source_id;                // which camera (or replay, or simulation) gave it
    std::uint64_t source_sequence = 0;    // the source's own frame counter (gaps = frames lost there)
    SteadyClock::time_point capture_time; // start of exposure where the driver says so, else arrival
    std::int64_t wall_time_ns = 0;        // capture time on the system clock (ns since the epoch), for logs
    cv::Mat gray;                         // CV_8UC1
    nlohmann::json metadata;              // optional per-frame data (replay ground truth, exposure, light)
};

} // namespace fima::server
