// Helpers shared by the store's source files; not part of its interface.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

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

} // namespace fima::server::store_detail
