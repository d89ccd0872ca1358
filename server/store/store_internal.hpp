// Helpers shared by the store's source files; not part of its interface.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"

namespace fima::server::store_detail {

inline std::int64_t nowMs() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

// Why `text` is not valid UTF-8 without control characters (tabs and line breaks allowed when
// `multiline`) of at most `max_bytes`, or nothing when it is.
std::optional<std::string> textProblem(std::string_view text, std::size_t max_bytes, bool multiline = false);

// `text` is valid UTF-8 without control characters (tabs and line breaks allowed when
// `multiline`) and at most `max_bytes` long; errors name `field`.
Status checkText(std::string_view field, std::string_view text, std::size_t max_bytes, bool multiline = false);

// A JSON column read back (settings' values, calibrations, events' data): parsed within the same
// limits as everything from outside (core/common/bounded_json.hpp), so that no stored value, even
// one a file written by an older build or by hand holds, is too deep to dump. A value that breaks
// them, or is not JSON, reads as null (which every reader refuses as it refused a malformed one:
// a setting takes its default, a calibration is unusable), so that an answer can still dump it.
nlohmann::json parseStoredJson(std::string_view text);

} // namespace fima::server::store_detail
