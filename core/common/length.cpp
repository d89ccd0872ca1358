#include "core/common/length.hpp"

#include <charconv>
#include <cmath>
#include <string>
#include <utility>

namespace fima {

Expected<double> parseLengthMm(std::string_view text) {
    const std::string original(text);
    while (!text.empty() && text.front() == ' ')
        text.remove_prefix(1);
    while (!text.empty() && text.back() == ' ')
        text.remove_suffix(1);
    double factor = 1.0;
    for (auto [suffix, f] : {std::pair{"mm", 1.0}, std::pair{"cm", 10.0}, std::pair{"in", 25.4}}) {
        const std::string_view s(suffix);
        if (text.size() > s.size() && text.substr(text.size() - s.size()) == s) {
            text.remove_suffix(s.size());
            while (!text.empty() && text.back() == ' ')
                text.remove_suffix(1);
            factor = f;
            break;
        }
    }
    double value = 0;
    const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (text.empty() || ec != std::errc() || end != text.data() + text.size() || !std::isfinite(value)) {
        return invalidArgument("'" + original + "' is not a length (write e.g. 50mm, 5cm or 2in)");
    }
    if (value <= 0) return invalidArgument("length '" + original + "' must be positive");
    return value * factor;
}

} // namespace fima
