// libFuzzer target: arbitrary bytes as JSON from outside through fima::parseBoundedJson, the one
// parser of every HTTP body, configuration backup, calibration file, docking geometry and replay
// sidecar (core/common/bounded_json.hpp). The first byte picks the limits: even, the defaults
// (depth 64, 16 MiB, 1 Mi values, 1 MiB strings); odd, small ones derived from it (depth 1-16,
// 1-256 values, strings of 0-31 bytes), so that short inputs reach every rule. Beyond the
// sanitizers' checks (a recursion as deep as the input would overflow ASan's stack) it aborts when
// - anything throws;
// - an accepted value is nested deeper, holds more values or a longer string or key than the
//   limits (measured here without recursion), or checkJsonLimits refuses it;
// - an accepted value's dump() does not parse again (within the same limits) to an equal value,
//   or nlohmann's own acceptor refuses the text;
// - a refusal's message names no rule ("JSON nested deeper than N levels", "JSON larger than",
//   "JSON holding more than", "JSON string/key longer than", "malformed JSON"), starts with
//   nlohmann's error id, is longer than 256 bytes, or says "malformed" of a text nlohmann accepts.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/bounded_json.hpp"

using nlohmann::json;

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

bool startsWith(std::string_view s, std::string_view prefix) { return s.substr(0, prefix.size()) == prefix; }

fima::JsonLimits limitsFor(std::uint8_t first) {
    fima::JsonLimits l;
    if (first % 2 == 0) return l;
    l.max_depth = 1 + (first >> 1) % 16;
    l.max_values = 1 + std::size_t{first} % 256;
    l.max_string_bytes = std::size_t{first} % 32;
    return l;
}

struct Measure {
    int depth = 0;
    std::size_t values = 0;
    std::size_t longest_text = 0;
};

// Depth, values and the longest string or key of `v`, with a stack of our own.
Measure measure(const json& v) {
    Measure m;
    std::vector<std::pair<const json*, int>> todo{{&v, 0}};
    while (!todo.empty()) {
        const auto [j, depth] = todo.back();
        todo.pop_back();
        ++m.values;
        if (j->is_string()) m.longest_text = std::max(m.longest_text, j->get_ref<const std::string&>().size());
        if (!j->is_structured()) continue;
        m.depth = std::max(m.depth, depth + 1);
        if (j->is_object()) {
            for (auto it = j->begin(); it != j->end(); ++it) {
                m.longest_text = std::max(m.longest_text, it.key().size());
                todo.emplace_back(&it.value(), depth + 1);
            }
        } else {
            for (const json& e : *j)
                todo.emplace_back(&e, depth + 1);
        }
    }
    return m;
}

bool namesARule(const std::string& m) {
    for (const char* rule : {"JSON nested deeper than ", "JSON larger than ", "JSON holding more than ",
                             "JSON string longer than ", "JSON key longer than ", "malformed JSON"}) {
        if (startsWith(m, rule)) return true;
    }
    return false;
}

void checkOne(std::string_view text, const fima::JsonLimits& limits) {
    auto parsed = fima::parseBoundedJson(text, limits);
    // nlohmann's acceptor: iterative, no DOM; the reference for "is it JSON at all".
    const bool is_json = json::accept(text.begin(), text.end());
    if (parsed) {
        check(is_json);
        const Measure m = measure(*parsed);
        check(m.depth <= limits.max_depth);
        check(m.values <= limits.max_values);
        check(m.longest_text <= limits.max_string_bytes);
        check(fima::checkJsonLimits(*parsed, limits).ok());
        // Safe to dump (depth-bounded recursion), and the dump is the same value again.
        const std::string dumped = parsed->dump();
        fima::JsonLimits again = limits;
        again.max_bytes = dumped.size(); // numbers may print longer than they were written
        auto reparsed = fima::parseBoundedJson(dumped, again);
        check(reparsed.ok() && *reparsed == *parsed);
        return;
    }
    const std::string& why = parsed.error().message;
    check(parsed.error().code == fima::Error::Code::InvalidArgument);
    check(namesARule(why));
    check(!startsWith(why, "malformed JSON: [json.exception")); // (the input itself may say anything)
    check(why.size() <= 256);
    if (startsWith(why, "malformed JSON")) check(!is_json);
    if (startsWith(why, "JSON larger than ")) check(text.size() > limits.max_bytes);
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size == 0) return 0;
    const fima::JsonLimits limits = limitsFor(data[0]);
    const std::string_view text(reinterpret_cast<const char*>(data) + 1, size - 1);
    try {
        checkOne(text, limits);
        // The size rule at its edge: the same text with a limit one byte short of it.
        if (!text.empty()) {
            fima::JsonLimits short_by_one = limits;
            short_by_one.max_bytes = text.size() - 1;
            auto refused = fima::parseBoundedJson(text, short_by_one);
            check(!refused && startsWith(refused.error().message, "JSON larger than "));
        }
    } catch (...) { std::abort(); }
    return 0;
}
