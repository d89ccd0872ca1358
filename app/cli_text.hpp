// The command line's text output and input, shared by its commands (fima config, fima client):
// tables aligned by display width, cells cut at a character boundary, fixed-point numbers, JSON,
// and the times a person types (ISO 8601 or milliseconds since 1970).
// Thread-safety: reentrant (the printers write to the stream they are given).
#pragma once

#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <iostream>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"

namespace fima::app {

// Characters, not bytes, of UTF-8 text (what a terminal's column count is, for Latin text).
[[nodiscard]] std::size_t displayWidth(std::string_view s);

// Rows printed as columns two spaces apart, each as wide as its widest cell; the first row is the
// header. Nothing but the header when there are no rows, so `empty` is printed instead.
void printTable(const std::vector<std::vector<std::string>>& rows, std::string_view empty,
                std::ostream& out = std::cout);

// One table cell: on one line, at most `max_bytes` (cut at a character boundary, with "...").
[[nodiscard]] std::string cell(std::string s, std::size_t max_bytes = 60);

// `v` with `decimals` digits after the point ("%.*f").
[[nodiscard]] std::string fixed(double v, int decimals);

// Indented JSON; invalid UTF-8 replaced, not thrown about.
void printJson(const nlohmann::json& j, std::ostream& out = std::cout);

[[nodiscard]] std::string joined(const std::vector<std::string>& parts, std::string_view separator);

// Milliseconds since 1970, or an ISO 8601 time: 2024-05-01, 2024-05-01T12:00, 2024-05-01T12:00:00,
// seconds with a fraction, a space for the T, and Z or an offset (+02:00); without one, UTC.
// (std::chrono::parse is not in GCC 12.) Errors name the text and the forms accepted.
[[nodiscard]] Expected<std::int64_t> parseTime(std::string_view text);

// `items` as a JSON array of toJson(item) (as_json), or as a table: `header`, then toRow(item)
// for each item, or `empty` when there are none.
template <typename Item, typename ToJson, typename ToRow>
void printItems(bool as_json, const std::vector<Item>& items, std::vector<std::string> header, ToJson&& toJson,
                ToRow&& toRow, std::string_view empty) {
    if (as_json) {
        nlohmann::json out = nlohmann::json::array();
        for (const Item& item : items)
            out.push_back(toJson(item));
        printJson(out, std::cout);
        return;
    }
    std::vector<std::vector<std::string>> rows{std::move(header)};
    for (const Item& item : items)
        rows.push_back(toRow(item));
    printTable(rows, empty, std::cout);
}

} // namespace fima::app
