// The live view's binary message read back (web/live_view.hpp): 4 bytes big-endian length N, N bytes
// of JSON, the JPEG. Shared by the live view's and the web API's tests.
#pragma once

#include <cstddef>
#include <string>

#include <nlohmann/json.hpp>

namespace fima::web::testing {

// N, the length of the message's JSON (0 when the message is shorter than its length field).
inline std::size_t liveMetaSize(const std::string& message) {
    if (message.size() < 4) return 0;
    return (std::size_t{static_cast<unsigned char>(message[0])} << 24) |
           (std::size_t{static_cast<unsigned char>(message[1])} << 16) |
           (std::size_t{static_cast<unsigned char>(message[2])} << 8) |
           std::size_t{static_cast<unsigned char>(message[3])};
}

// The message's JSON (null when it has none or is cut short).
inline nlohmann::json liveMeta(const std::string& message) {
    const std::size_t n = liveMetaSize(message);
    if (n == 0 || 4 + n > message.size()) return nlohmann::json();
    return nlohmann::json::parse(message.substr(4, n));
}

} // namespace fima::web::testing
