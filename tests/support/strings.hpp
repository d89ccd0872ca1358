// Text checks shared by the test suites: whether a message, a body or an output holds a fragment.
#pragma once

#include <string_view>

namespace fima::testing {

// Whether `part` occurs in `text`.
inline bool contains(std::string_view text, std::string_view part) { return text.find(part) != std::string_view::npos; }

} // namespace fima::testing
