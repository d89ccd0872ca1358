// server/service/reader_health: the fault rule of docs/modbus.md (status word) and the stream's
// reader state bits, case by case: each cause alone sets the fault; a finished replay is neither
// ready nor at fault.
#include <gtest/gtest.h>

#include "protocol/stream_messages.hpp"
#include "server/service/reader_health.hpp"

namespace {

using fima::server::CaptureState;
using fima::server::HealthInputs;
using fima::server::readerHealth;
namespace ps = fima::protocol::stream;

HealthInputs reading() {
    HealthInputs in;
    in.capture = CaptureState::Reading;
    return in;
}

TEST(ReaderHealth, ReadingWithNothingWrongIsReadyWithoutFault) {
    const auto h = readerHealth(reading());
    EXPECT_TRUE(h.ready);
    EXPECT_FALSE(h.fault);
    EXPECT_FALSE(h.finished);
    EXPECT_EQ(fima::server::streamReaderState(h), ps::kStateReady);
}

TEST(ReaderHealth, EachCauseAloneIsAFault) {
    HealthInputs lost = reading();
    lost.capture = CaptureState::Lost;
    EXPECT_TRUE(readerHealth(lost).fault);
    EXPECT_FALSE(readerHealth(lost).ready);
    for (bool HealthInputs::*cause : {&HealthInputs::store_fault, &HealthInputs::calibration_mismatch,
                                      &HealthInputs::light_fault, &HealthInputs::image_degraded}) {
        HealthInputs in = reading();
        in.*cause = true;
        const auto h = readerHealth(in);
        EXPECT_TRUE(h.fault);
        EXPECT_TRUE(h.ready) << "the camera still delivers frames";
        EXPECT_EQ(fima::server::streamReaderState(h) & ps::kStateFault, ps::kStateFault);
    }
}

TEST(ReaderHealth, AnImageTooDegradedHasItsOwnBitBesideTheFault) {
    HealthInputs in = reading();
    in.image_degraded = true;
    const auto h = readerHealth(in);
    EXPECT_TRUE(h.image_degraded);
    EXPECT_EQ(fima::server::streamReaderState(h), ps::kStateReady | ps::kStateFault | ps::kStateImageDegraded);
}

TEST(ReaderHealth, AFinishedReplayIsNeitherReadyNorAtFault) {
    HealthInputs in;
    in.capture = CaptureState::Finished;
    const auto h = readerHealth(in);
    EXPECT_FALSE(h.ready);
    EXPECT_FALSE(h.fault);
    EXPECT_TRUE(h.finished);
    EXPECT_EQ(fima::server::streamReaderState(h), ps::kStateFinished);
    in.store_fault = true; // a finished replay with a store that refuses writes is at fault
    EXPECT_TRUE(readerHealth(in).fault);
}

} // namespace
