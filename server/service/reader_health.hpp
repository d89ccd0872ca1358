// The reader's health as the plant sees it (docs/modbus.md, status word; docs/protocol.md,
// reader state): ready while the camera delivers frames; fault while the camera is lost, the
// store refuses writes, the active calibration does not fit the camera's image size, the
// configured fill light could not be opened, or the image is too degraded for valid poses. A
// replay that reached its end is neither ready nor at fault: it is finished, on purpose.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <cstdint>

#include "server/supervision/liveness_monitor.hpp"

namespace fima::server {

struct HealthInputs {
    CaptureState capture = CaptureState::Lost;
    bool store_fault = false;          // the store refuses writes (Housekeeping::storeFault)
    bool calibration_mismatch = false; // made for another image size (IntrinsicsChoice::mismatch)
    bool light_fault = false;          // light.driver gpio or pwm, and it could not be opened
    bool image_degraded = false;       // DegradedImageMonitor's alarm
};

struct ReaderHealth {
    bool ready = false;
    bool fault = false;
    bool finished = false;
    bool image_degraded = false;
};

[[nodiscard]] ReaderHealth readerHealth(const HealthInputs& in);

// The stream's reader state bits (protocol::stream::kStateReady, ...).
[[nodiscard]] std::uint16_t streamReaderState(const ReaderHealth& health);

} // namespace fima::server
