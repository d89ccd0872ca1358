#include "core/common/log_text.hpp"

#include <array>

namespace fima {

std::string logText(std::string_view text, std::size_t max_bytes) {
    static constexpr std::array<char, 16> kHex{'0', '1', '2', '3', '4', '5', '6', '7',
                                               '8', '9', 'a', 'b', 'c', 'd', 'e', 'f'};
    const std::string_view kept = text.substr(0, max_bytes);
    std::string out;
    out.reserve(kept.size() + 16);
    for (const char c : kept) {
        const auto byte = static_cast<unsigned char>(c);
        if (byte < 0x20 || byte == 0x7f) {
            out += "\\x";
            out += kHex[byte >> 4];
            out += kHex[byte & 0xf];
        } else {
            out += c;
        }
    }
    if (kept.size() < text.size()) out += "...(" + std::to_string(text.size()) + " bytes)";
    return out;
}

} // namespace fima
