// What the fleet publisher tells the plant about the reader beside its results: the reader's and
// each camera's health, faults and counters, as the reader service already computes them for
// /api/status, the Modbus registers and the stream (app/reader_service.cpp fills it; nothing here
// computes them a second way).
// Thread-safety: value types.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "protocol/reader_result.hpp"

namespace fima::fleet {

struct CameraSnapshot {
    int number = 1;   // 1.. (FrameResult::camera_number)
    std::string name; // the camera's name (the Sparkplug device id, sanitized)
    // server/service/reader_health.hpp's rule: what the Modbus status word's bits say.
    bool ready = false;
    bool fault = false;
    bool finished = false;
    bool image_degraded = false;
    // The faults behind `fault`, each alone.
    bool camera_fault = false;         // the camera lost (CaptureLoop::cameraOk false)
    bool light_fault = false;          // the configured light could not be opened
    bool calibration_mismatch = false; // the active calibration is for another image size
    bool pose_unavailable = false;     // frames get no pose (no intrinsics for the image size, ...)
    bool light_on = false;
    protocol::ReaderCounters counters; // ReaderService::counters()
    double read_ratio = 0;             // reads / (reads + no-reads) since start, 0..1
};

struct ReaderSnapshot {
    std::uint32_t uptime_s = 0;
    bool store_fault = false;       // the store fault bit (Housekeeping::storeFault)
    std::string store_state = "ok"; // /api/status "store.state"
    std::string clock = "unknown";  // protocol::clockSyncName
    std::vector<CameraSnapshot> cameras;
};

} // namespace fima::fleet
