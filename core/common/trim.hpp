// `s` without the spaces at its ends (only ' ': a tab or a line break is the caller's to refuse).
// Thread-safety: a pure function.
#pragma once

#include <string_view>

namespace fima {

[[nodiscard]] inline std::string_view trimSpaces(std::string_view s) {
    while (!s.empty() && s.front() == ' ')
        s.remove_prefix(1);
    while (!s.empty() && s.back() == ' ')
        s.remove_suffix(1);
    return s;
}

} // namespace fima
