// Lengths as people write them: "50mm", "5 cm", "2in" or a bare number of millimetres.
// Thread-safety: pure function; reentrant.
#pragma once

#include <string_view>

#include "core/common/expected.hpp"

namespace fima {

// Parses a length such as "50mm", "5 cm", "2in" or "50" (millimetres) into millimetres.
// Errors: not a number, not finite, or not positive.
[[nodiscard]] Expected<double> parseLengthMm(std::string_view text);

} // namespace fima
