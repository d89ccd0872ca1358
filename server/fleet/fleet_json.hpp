// The fleet publisher's plain JSON mode (mqtt.mode json), for plants without Sparkplug: the topics
// and payloads, as pure functions (docs/fleet.md "JSON mode"):
//   fima/<node>/status            retained: the reader ("state": "online"; the last will, and a
//                                 clean stop, leave {"state": "offline"})
//   fima/<node>/<camera>/status   retained: a camera's health, faults and counters
//   fima/<node>/<camera>/result   the latest result, on change, at most mqtt.max_rate_hz
// <node> and <camera> are the Sparkplug ids (sanitized the same way).
// Thread-safety: pure functions; reentrant.
#pragma once

#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "server/fleet/reader_snapshot.hpp"
#include "server/fleet/sparkplug.hpp"

namespace fima::fleet {

inline constexpr std::string_view kJsonTopicRoot = "fima";

[[nodiscard]] std::string jsonNodeTopic(std::string_view node);                           // fima/<node>/status
[[nodiscard]] std::string jsonCameraTopic(std::string_view node, std::string_view camera, // fima/<node>/<camera>/<leaf>
                                          std::string_view leaf);

// {"state": "online", "version", "uptime_s", "store_fault", "store_state", "clock", "cameras": [names]}.
[[nodiscard]] nlohmann::json jsonNodeStatus(const NodeInfo& info, const ReaderSnapshot& snapshot,
                                            const std::vector<std::string>& camera_ids);
// {"state": "offline"}: the last will and the clean stop's.
[[nodiscard]] std::string jsonOffline();
// {"camera", "number", "ready", "fault", "finished", "light_on", "faults": {...}, "counters": {...}}.
[[nodiscard]] nlohmann::json jsonCameraStatus(std::string_view camera_id, const CameraSnapshot& status);
// The result as the stream's `fima client --json` names its fields: sequence, capture_time_ms,
// state, payload, read_by, ids, pose (with valid, status, sd), docking, latency_ms.
[[nodiscard]] nlohmann::json jsonResult(std::string_view camera_id, const CameraResult& latest);

} // namespace fima::fleet
