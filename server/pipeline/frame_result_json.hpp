// A frame's result as JSON: for recordings (frames.jsonl), the HTTP API and the event log.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <nlohmann/json.hpp>

#include "server/pipeline/frame_result.hpp"

namespace fima::server {

// {"stream","sequence","source","source_sequence","capture_wall_ns","state","detections":[...],
//  "poses":[{"payload","pose":{...},"docking":{...}}],"latency_ms","detect_ms","stage_ms":{...}}
// Detections as detect::detectionsJson (DAH mode), poses as pose::poseJson / dockingJson.
[[nodiscard]] nlohmann::json frameResultJson(const FrameResult& result);

// The part of a result that depends only on the pixels and the order of frames: the detections
// and the poses, without times. Two runs over the same frames give equal values (record/replay).
[[nodiscard]] nlohmann::json deterministicPart(const nlohmann::json& frame_result_json);

} // namespace fima::server
