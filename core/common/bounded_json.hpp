// JSON from outside (HTTP bodies, configuration backups, calibration files, replay sidecars,
// docking geometry files), parsed within limits that hold before anything is built: nlohmann's
// SAX parser walks the text once (iteratively: no recursion, whatever the depth) while a counting
// handler checks the nesting depth, the number of values and each string's and key's length, and
// stops at the first rule broken; only text within every rule becomes a DOM. So no value that
// came from outside is ever deep enough for nlohmann's recursive dump(), copy or comparison to
// overflow the stack (a field nested 100 000 deep did), nor can a small text become a large answer
// (dump(2) of a 1 000-deep field indents quadratically).
//
// Errors (InvalidArgument) name the rule broken, in words a client can act on, and never carry a
// library's text beyond nlohmann's position and reason for malformed JSON:
//   "JSON larger than 16777216 bytes"             the text, checked first
//   "JSON nested deeper than 64 levels"           arrays and objects inside one another
//   "JSON holding more than 1048576 values"       every value counts: scalars, arrays, objects
//   "JSON string longer than 1048576 bytes"       (or "JSON key longer than ...")
//   "malformed JSON: parse error at line 1, column 5: syntax error while parsing value - ..."
// Thread-safety: pure functions; reentrant.
#pragma once

#include <cstddef>
#include <string_view>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"

namespace fima {

struct JsonLimits {
    // Arrays and objects inside one another: a scalar alone is depth 0, [] and {} are 1, [[1]] is 2.
    int max_depth = 64;
    // The text's size in bytes.
    std::size_t max_bytes = std::size_t{16} * 1024 * 1024;
    // Every value (scalars, arrays and objects; an object's keys are not values of their own).
    std::size_t max_values = std::size_t{1} << 20;
    // Each string value and each key, in bytes (after unescaping).
    std::size_t max_string_bytes = std::size_t{1} << 20;
};

// The JSON text `text` (one value, nothing but white space after it, no comments) as a DOM,
// when it keeps every rule of `limits`; the first rule it breaks otherwise, or why it is not JSON.
// A refusal costs one pass over the text at most and no stack: 100 000 nested brackets are
// refused at the 65th.
[[nodiscard]] Expected<nlohmann::json> parseBoundedJson(std::string_view text, JsonLimits limits = {});

// The same rules (but max_bytes) for a value already in memory, e.g. one a caller built rather
// than parsed; walks it without recursion, so any depth is safe to check. Errors as above.
[[nodiscard]] Status checkJsonLimits(const nlohmann::json& value, JsonLimits limits = {});

// Whether `message` (an error of the functions above) says a limit was broken, rather than
// that the text is not JSON.
[[nodiscard]] bool isJsonLimitError(std::string_view message);

} // namespace fima
