#include "core/common/bounded_json.hpp"

#include <string>
#include <utility>
#include <vector>

namespace fima {
namespace {

using nlohmann::json;

std::string tooDeep(int max_depth) { return "JSON nested deeper than " + std::to_string(max_depth) + " levels"; }
std::string tooMany(std::size_t max_values) {
    return "JSON holding more than " + std::to_string(max_values) + " values";
}
std::string tooLong(const char* what, std::size_t max_bytes) {
    return std::string("JSON ") + what + " longer than " + std::to_string(max_bytes) + " bytes";
}

// nlohmann's message without its "[json.exception.parse_error.101] " prefix: the position and the
// reason are the client's to read, the library's error ids are not. At most 200 bytes (its "last
// read" quotes the token, which may be a long string), cut at a character's start.
std::string withoutLibraryId(std::string_view what) {
    constexpr std::size_t kMaxBytes = 200;
    if (!what.empty() && what.front() == '[') {
        const auto end = what.find("] ");
        if (end != std::string_view::npos) what.remove_prefix(end + 2);
    }
    std::string out(what.substr(0, kMaxBytes));
    if (what.size() > kMaxBytes) {
        while (!out.empty() && (static_cast<unsigned char>(out.back()) & 0xC0) == 0x80)
            out.pop_back();
        if (!out.empty() && static_cast<unsigned char>(out.back()) >= 0xC0) out.pop_back();
        out += "...";
    }
    return out;
}

// The SAX handler: counts as the parser goes and answers false (stop) at the first rule broken.
// Each callback is O(1); nothing is kept but counters, so the pass needs no memory of its own.
class LimitCounter {
  public:
    explicit LimitCounter(const JsonLimits& limits) : limits_(limits) {}

    bool null() { return value(); }
    bool boolean(bool /*v*/) { return value(); }
    bool number_integer(json::number_integer_t /*v*/) { return value(); }
    bool number_unsigned(json::number_unsigned_t /*v*/) { return value(); }
    bool number_float(json::number_float_t /*v*/, const json::string_t& /*text*/) { return value(); }
    bool string(json::string_t& s) { return value() && text("string", s.size()); }
    bool binary(json::binary_t& /*b*/) { return value(); } // not produced by JSON text
    bool key(json::string_t& k) { return text("key", k.size()); }
    bool start_object(std::size_t /*elements*/) { return value() && open(); }
    bool end_object() { return close(); }
    bool start_array(std::size_t /*elements*/) { return value() && open(); }
    bool end_array() { return close(); }
    bool parse_error(std::size_t /*position*/, const std::string& /*last_token*/,
                     const nlohmann::detail::exception& e) {
        refuse("malformed JSON: " + withoutLibraryId(e.what()));
        return false;
    }

    [[nodiscard]] const std::string& problem() const { return problem_; }

  private:
    bool value() {
        if (++values_ <= limits_.max_values) return true;
        return refuse(tooMany(limits_.max_values));
    }
    bool text(const char* what, std::size_t bytes) {
        if (bytes <= limits_.max_string_bytes) return true;
        return refuse(tooLong(what, limits_.max_string_bytes));
    }
    bool open() {
        if (++depth_ <= limits_.max_depth) return true;
        return refuse(tooDeep(limits_.max_depth));
    }
    bool close() {
        --depth_;
        return true;
    }
    bool refuse(std::string why) {
        if (problem_.empty()) problem_ = std::move(why);
        return false;
    }

    JsonLimits limits_;
    int depth_ = 0;
    std::size_t values_ = 0;
    std::string problem_;
};

} // namespace

Expected<json> parseBoundedJson(std::string_view text, JsonLimits limits) {
    if (text.size() > limits.max_bytes)
        return invalidArgument("JSON larger than " + std::to_string(limits.max_bytes) + " bytes");
    LimitCounter counter(limits);
    const bool within = json::sax_parse(text.begin(), text.end(), &counter, json::input_format_t::json,
                                        /*strict=*/true, /*ignore_comments=*/false);
    if (!within) {
        return invalidArgument(counter.problem().empty() ? std::string("malformed JSON") : counter.problem());
    }
    // Within every rule: the DOM parser (iterative as well) builds what the counter has walked.
    json value = json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
    if (value.is_discarded()) return invalidArgument("malformed JSON");
    return value;
}

Status checkJsonLimits(const json& value, JsonLimits limits) {
    // Depth first with a stack of our own: (value, how many arrays and objects hold it). Values are
    // counted as they are put on it, so the stack never holds more than max_values.
    std::vector<std::pair<const json*, int>> todo{{&value, 0}};
    std::size_t values = 1;
    if (values > limits.max_values) return invalidArgument(tooMany(limits.max_values));
    const auto push = [&](const json& v, int depth) {
        if (++values > limits.max_values) return false;
        todo.emplace_back(&v, depth);
        return true;
    };
    while (!todo.empty()) {
        const auto [v, depth] = todo.back();
        todo.pop_back();
        if (v->is_string()) {
            if (v->get_ref<const json::string_t&>().size() > limits.max_string_bytes)
                return invalidArgument(tooLong("string", limits.max_string_bytes));
            continue;
        }
        if (!v->is_structured()) continue;
        if (depth + 1 > limits.max_depth) return invalidArgument(tooDeep(limits.max_depth));
        if (v->is_object()) {
            for (auto it = v->begin(); it != v->end(); ++it) {
                if (it.key().size() > limits.max_string_bytes)
                    return invalidArgument(tooLong("key", limits.max_string_bytes));
                if (!push(it.value(), depth + 1)) return invalidArgument(tooMany(limits.max_values));
            }
        } else {
            for (const json& element : *v) {
                if (!push(element, depth + 1)) return invalidArgument(tooMany(limits.max_values));
            }
        }
    }
    return Done{};
}

bool isJsonLimitError(std::string_view message) { return message.rfind("JSON ", 0) == 0; }

} // namespace fima
