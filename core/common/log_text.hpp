// Text from outside (a user name, a header, a file name) as it may go into a log line or an
// event: control characters escaped, so that it cannot forge a line or a terminal escape, and cut
// to a length, so that a 60 KB name does not make a 60 KB line.
// Thread-safety: pure function; reentrant.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace fima {

// `text` with every byte below 0x20 and 0x7f written as \xNN, cut after `max_bytes` of it with
// "...(N bytes)" telling the whole length. Idempotent for a result under max_bytes (a message
// escaped where it is made passes the log's own escaping unchanged). Valid UTF-8 passes as it is
// (a cut may end inside a character; the result is for reading, not parsing).
[[nodiscard]] std::string logText(std::string_view text, std::size_t max_bytes = 512);

} // namespace fima
