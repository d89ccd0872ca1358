#include "server/service/reader_health.hpp"

#include "protocol/stream_messages.hpp"

namespace fima::server {

ReaderHealth readerHealth(const HealthInputs& in) {
    ReaderHealth h;
    h.ready = in.capture == CaptureState::Reading;
    h.finished = in.capture == CaptureState::Finished;
    h.image_degraded = in.image_degraded;
    h.fault = in.capture == CaptureState::Lost || in.store_fault || in.calibration_mismatch || in.light_fault ||
              in.image_degraded;
    return h;
}

std::uint16_t streamReaderState(const ReaderHealth& health) {
    namespace ps = protocol::stream;
    std::uint16_t s = 0;
    if (health.ready) s |= ps::kStateReady;
    if (health.fault) s |= ps::kStateFault;
    if (health.finished) s |= ps::kStateFinished;
    if (health.image_degraded) s |= ps::kStateImageDegraded;
    return s;
}

} // namespace fima::server
