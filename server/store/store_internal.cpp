#include "server/store/store_internal.hpp"

#include "core/common/bounded_json.hpp"

namespace fima::server::store_detail {

std::optional<std::string> textProblem(std::string_view text, std::size_t max_bytes, bool multiline) {
    auto refuse = [](std::string why) { return std::optional<std::string>(std::move(why)); };
    if (text.size() > max_bytes) return refuse("longer than " + std::to_string(max_bytes) + " bytes");
    std::size_t i = 0;
    while (i < text.size()) {
        const auto c = static_cast<unsigned char>(text[i]);
        if (c < 0x20 || c == 0x7f) {
            if (!(multiline && (c == '\t' || c == '\n' || c == '\r'))) return refuse("holds a control character");
        }
        std::size_t extra = 0;
        unsigned min = 0;
        if (c >= 0xf0 && c <= 0xf4) {
            extra = 3, min = 0x10000;
        } else if (c >= 0xe0 && c <= 0xef) {
            extra = 2, min = 0x800;
        } else if (c >= 0xc2 && c <= 0xdf) {
            extra = 1, min = 0x80;
        } else if (c >= 0x80) {
            return refuse("is not valid UTF-8");
        }
        if (i + extra >= text.size() && extra > 0) return refuse("is not valid UTF-8");
        unsigned code = extra == 0 ? c : (c & (0x3fU >> extra));
        for (std::size_t k = 1; k <= extra; ++k) {
            const auto cc = static_cast<unsigned char>(text[i + k]);
            if ((cc & 0xc0) != 0x80) return refuse("is not valid UTF-8");
            code = (code << 6) | (cc & 0x3fU);
        }
        if (code < min || code > 0x10ffff || (code >= 0xd800 && code <= 0xdfff)) return refuse("is not valid UTF-8");
        i += 1 + extra;
    }
    return std::nullopt;
}

Status checkText(std::string_view field, std::string_view text, std::size_t max_bytes, bool multiline) {
    if (auto problem = textProblem(text, max_bytes, multiline))
        return invalidArgument(std::string(field) + ": " + *problem);
    return Done{};
}

nlohmann::json parseStoredJson(std::string_view text) {
    auto parsed = parseBoundedJson(text);
    if (!parsed) return nullptr;
    return std::move(*parsed);
}

} // namespace fima::server::store_detail
