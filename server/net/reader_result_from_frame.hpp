// From the pipeline's result of one frame to the flat result the plant's machines receive: the one
// conversion shared by the Modbus listener and the binary stream, so that both always say the same.
//
// The first pattern of the frame (detection.patterns[0], the detector's best) is the one reported:
// its payload, ids and sub-marker mask, how it was read, its pose (camera_from_target, Euler angles
// R = Rz(yaw) Ry(pitch) Rx(roll)), docking output and RMS. Values that are not finite read 0 and
// clear the validity flag they belong to.
// Thread-safety: pure functions; reentrant.
#pragma once

#include "core/detect/detection.hpp"
#include "protocol/reader_result.hpp"
#include "server/pipeline/frame_result.hpp"

namespace fima::server {

// How a pattern's payload was established: the detector's own account (PatternDetection::read_by:
// the paper's rule, a boxed Data Matrix alone, or both ArUco ids and the registry), not a guess
// from the sub-markers found. None for a record the detector did not fill.
[[nodiscard]] protocol::ReadBy readByOf(const detect::PatternDetection& pattern);

// The flat result of `result`. sequence and frame_number are the low 32 bits of the stream's and
// the camera's counters; capture_time_ms is Frame::wall_time_ns in ms (0 when unknown or before
// the epoch); capture_mono_ms is Frame::capture_time on the monotonic clock (0 when unset);
// latency_ms is capture to emission (0 when negative or unknown).
[[nodiscard]] protocol::ReaderResult readerResultFromFrame(const FrameResult& result);

} // namespace fima::server
