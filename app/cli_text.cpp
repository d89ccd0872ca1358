#include "app/cli_text.hpp"

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <iostream>

namespace fima::app {

std::size_t displayWidth(std::string_view s) {
    return static_cast<std::size_t>(
        std::count_if(s.begin(), s.end(), [](char c) { return (static_cast<unsigned char>(c) & 0xC0) != 0x80; }));
}

void printTable(const std::vector<std::vector<std::string>>& rows, std::string_view empty, std::ostream& out) {
    if (rows.size() <= 1) {
        out << empty << '\n';
        return;
    }
    std::vector<std::size_t> widths;
    for (const auto& row : rows) {
        widths.resize(std::max(widths.size(), row.size()), 0);
        for (std::size_t i = 0; i < row.size(); ++i)
            widths[i] = std::max(widths[i], displayWidth(row[i]));
    }
    for (const auto& row : rows) {
        std::string line;
        for (std::size_t i = 0; i < row.size(); ++i) {
            line += row[i];
            if (i + 1 < row.size()) line.append(widths[i] - displayWidth(row[i]) + 2, ' ');
        }
        while (!line.empty() && line.back() == ' ')
            line.pop_back();
        out << line << '\n';
    }
}

std::string cell(std::string s, std::size_t max_bytes) {
    std::replace_if(
        s.begin(), s.end(), [](char c) { return c == '\n' || c == '\r' || c == '\t'; }, ' ');
    if (s.size() <= max_bytes) return s;
    s.resize(max_bytes - 3);
    while (!s.empty() && (static_cast<unsigned char>(s.back()) & 0xC0) == 0x80)
        s.pop_back();
    if (!s.empty() && static_cast<unsigned char>(s.back()) >= 0xC0) s.pop_back();
    return s + "...";
}

std::string fixed(double v, int decimals) {
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "%.*f", decimals, v);
    return buffer;
}

void printJson(const nlohmann::json& j, std::ostream& out) {
    out << j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) << '\n';
}

std::string joined(const std::vector<std::string>& parts, std::string_view separator) {
    std::string out;
    for (const auto& p : parts)
        out += (out.empty() ? "" : std::string(separator)) + p;
    return out;
}

namespace {

// `n` decimal digits at `text[pos]`, or -1.
int digitsAt(std::string_view text, std::size_t pos, std::size_t n) {
    if (pos + n > text.size()) return -1;
    int value = 0;
    const auto [end, ec] = std::from_chars(text.data() + pos, text.data() + pos + n, value);
    return ec == std::errc() && end == text.data() + pos + n ? value : -1;
}

} // namespace

Expected<std::int64_t> parseTime(std::string_view text) {
    const auto bad = [&] {
        return invalidArgument("'" + std::string(text) +
                               "' is not a time: give milliseconds since 1970 or ISO 8601 such as "
                               "2024-05-01T12:00:00Z");
    };
    if (!text.empty() && text.find_first_not_of("0123456789") == std::string_view::npos) {
        std::int64_t ms = 0;
        const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), ms);
        if (ec != std::errc() || end != text.data() + text.size()) return bad();
        return ms;
    }
    const int year = digitsAt(text, 0, 4), month = digitsAt(text, 5, 2), day = digitsAt(text, 8, 2);
    if (year < 0 || month < 0 || day < 0 || text[4] != '-' || text[7] != '-') return bad();
    const std::chrono::year_month_day date{std::chrono::year(year), std::chrono::month(static_cast<unsigned>(month)),
                                           std::chrono::day(static_cast<unsigned>(day))};
    if (!date.ok()) return bad();
    std::int64_t ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::sys_days(date).time_since_epoch()).count();
    std::size_t i = 10;
    if (i < text.size() && (text[i] == 'T' || text[i] == ' ')) {
        const int hour = digitsAt(text, i + 1, 2), minute = digitsAt(text, i + 4, 2);
        if (hour < 0 || hour > 23 || minute < 0 || minute > 59 || text[i + 3] != ':') return bad();
        ms += (hour * 3600LL + minute * 60LL) * 1000;
        i += 6;
        if (i < text.size() && text[i] == ':') {
            const int second = digitsAt(text, i + 1, 2);
            if (second < 0 || second > 59) return bad();
            ms += second * 1000LL;
            i += 3;
            if (i < text.size() && (text[i] == '.' || text[i] == ',')) {
                std::int64_t scale = 100;
                for (++i; i < text.size() && text[i] >= '0' && text[i] <= '9'; ++i, scale /= 10)
                    ms += (text[i] - '0') * scale;
            }
        }
    }
    if (i < text.size()) {
        if (text[i] == 'Z' && i + 1 == text.size()) return ms;
        const int hours = digitsAt(text, i + 1, 2), minutes = digitsAt(text, i + 4, 2);
        if ((text[i] != '+' && text[i] != '-') || hours < 0 || hours > 23 || minutes < 0 || minutes > 59 ||
            text[i + 3] != ':' || i + 6 != text.size()) {
            return bad();
        }
        const std::int64_t offset = (hours * 60LL + minutes) * 60'000;
        ms += text[i] == '+' ? -offset : offset; // 12:00+02:00 is 10:00 UTC
    }
    return ms;
}

} // namespace fima::app
