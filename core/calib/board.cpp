#include "core/calib/board.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <set>
#include <utility>

#include "core/common/length.hpp"
#include "core/common/trim.hpp"
#include "core/marker/marker_render.hpp"
#include "core/marker/print_page.hpp"

namespace fima::calib {
namespace {

using marker::formatNumber;
using marker::InkRect;

struct NamedDictionary {
    const char* name;
    cv::aruco::PREDEFINED_DICTIONARY_NAME id;
};

constexpr std::array<NamedDictionary, 21> kDictionaries{{
    {"DICT_4X4_50", cv::aruco::DICT_4X4_50},
    {"DICT_4X4_100", cv::aruco::DICT_4X4_100},
    {"DICT_4X4_250", cv::aruco::DICT_4X4_250},
    {"DICT_4X4_1000", cv::aruco::DICT_4X4_1000},
    {"DICT_5X5_50", cv::aruco::DICT_5X5_50},
    {"DICT_5X5_100", cv::aruco::DICT_5X5_100},
    {"DICT_5X5_250", cv::aruco::DICT_5X5_250},
    {"DICT_5X5_1000", cv::aruco::DICT_5X5_1000},
    {"DICT_6X6_50", cv::aruco::DICT_6X6_50},
    {"DICT_6X6_100", cv::aruco::DICT_6X6_100},
    {"DICT_6X6_250", cv::aruco::DICT_6X6_250},
    {"DICT_6X6_1000", cv::aruco::DICT_6X6_1000},
    {"DICT_7X7_50", cv::aruco::DICT_7X7_50},
    {"DICT_7X7_100", cv::aruco::DICT_7X7_100},
    {"DICT_7X7_250", cv::aruco::DICT_7X7_250},
    {"DICT_7X7_1000", cv::aruco::DICT_7X7_1000},
    {"DICT_ARUCO_ORIGINAL", cv::aruco::DICT_ARUCO_ORIGINAL},
    {"DICT_APRILTAG_16h5", cv::aruco::DICT_APRILTAG_16h5},
    {"DICT_APRILTAG_25h9", cv::aruco::DICT_APRILTAG_25h9},
    {"DICT_APRILTAG_36h10", cv::aruco::DICT_APRILTAG_36h10},
    {"DICT_APRILTAG_36h11", cv::aruco::DICT_APRILTAG_36h11},
}};

const NamedDictionary* findDictionary(const std::string& name) {
    for (const auto& d : kDictionaries) {
        if (name == d.name) return &d;
    }
    return nullptr;
}

bool parseInt(std::string_view s, int& out) {
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), out);
    return !s.empty() && ec == std::errc() && end == s.data() + s.size();
}

// "9x6" (or "9X6") into 9 and 6.
bool parseCounts(std::string_view s, int& cols, int& rows) {
    const std::size_t x = s.find_first_of("xX");
    return x != std::string_view::npos && parseInt(s.substr(0, x), cols) && parseInt(s.substr(x + 1), rows);
}

std::string mm(double v) { return formatNumber("%g", v) + " mm"; }

std::vector<InkRect> shifted(std::vector<InkRect> ink, double dx, double dy) {
    for (auto& r : ink) {
        r.x += dx;
        r.y += dy;
    }
    return ink;
}

} // namespace

const std::vector<std::string>& dictionaryNames() {
    static const std::vector<std::string> names = [] {
        std::vector<std::string> v;
        v.reserve(kDictionaries.size());
        for (const auto& d : kDictionaries)
            v.emplace_back(d.name);
        return v;
    }();
    return names;
}

Status validateBoard(const BoardSpec& spec) {
    if (spec.squares_x < kMinSquares || spec.squares_x > kMaxSquares || spec.squares_y < kMinSquares ||
        spec.squares_y > kMaxSquares) {
        return invalidArgument("squares must be between " + std::to_string(kMinSquares) + " and " +
                               std::to_string(kMaxSquares) + " each way (got " + std::to_string(spec.squares_x) + "x" +
                               std::to_string(spec.squares_y) + ")");
    }
    if (!(std::isfinite(spec.square_mm) && spec.square_mm > 0)) return invalidArgument("square must be positive");
    if (!(std::isfinite(spec.marker_mm) && spec.marker_mm > 0)) return invalidArgument("marker must be positive");
    if (spec.widthMm() > kMaxBoardSideMm || spec.heightMm() > kMaxBoardSideMm) {
        return invalidArgument("the board would be " + mm(spec.widthMm()) + " x " + mm(spec.heightMm()) + ", over " +
                               mm(kMaxBoardSideMm));
    }
    const double ratio = spec.marker_mm / spec.square_mm;
    if (ratio < kMinMarkerRatio || ratio > kMaxMarkerRatio) {
        return invalidArgument("marker " + mm(spec.marker_mm) + " is " + formatNumber("%.2f", ratio) + " of the " +
                               mm(spec.square_mm) + " square; it must be " + formatNumber("%.1f", kMinMarkerRatio) +
                               " to " + formatNumber("%.1f", kMaxMarkerRatio) + " of it");
    }
    const NamedDictionary* dict = findDictionary(spec.dictionary);
    if (dict == nullptr) {
        std::string all;
        for (const auto& n : dictionaryNames())
            all += (all.empty() ? "" : ", ") + n;
        return invalidArgument("unknown dictionary '" + spec.dictionary + "' (use one of " + all + ")");
    }
    const int available = cv::aruco::getPredefinedDictionary(dict->id)->bytesList.rows;
    if (spec.markerCount() > available) {
        return invalidArgument("a " + std::to_string(spec.squares_x) + "x" + std::to_string(spec.squares_y) +
                               " board needs " + std::to_string(spec.markerCount()) + " markers but " +
                               spec.dictionary + " has " + std::to_string(available) +
                               ": use a larger dictionary or fewer squares");
    }
    return Done{};
}

Expected<BoardSpec> parseBoardSpec(std::string_view text) {
    const std::string original(text);
    auto bad = [&](const std::string& why) {
        return invalidArgument("board spec '" + original + "': " + why + " (write e.g. " +
                               formatBoardSpec(BoardSpec{}) + ")");
    };
    std::string_view rest = trimSpaces(text);
    constexpr std::string_view kPrefix = "charuco";
    if (rest.substr(0, kPrefix.size()) != kPrefix) return bad("it must start with 'charuco:'");
    rest.remove_prefix(kPrefix.size());
    BoardSpec spec;
    if (!rest.empty()) {
        if (rest.front() != ':') return bad("'charuco' must be followed by ':'");
        rest.remove_prefix(1);
        std::set<std::string> seen;
        bool first = true;
        while (true) {
            const std::size_t comma = rest.find(',');
            const std::string_view item = trimSpaces(rest.substr(0, comma));
            if (item.empty()) return bad("empty field");
            const std::size_t eq = item.find('=');
            if (eq == std::string_view::npos) {
                if (!first)
                    return bad("unknown field '" + std::string(item) + "' (use COLSxROWS, square=, marker=, dict=)");
                if (!parseCounts(item, spec.squares_x, spec.squares_y)) {
                    return bad("'" + std::string(item) + "' is not COLSxROWS (squares across x down, e.g. 9x6)");
                }
            } else {
                const std::string key(trimSpaces(item.substr(0, eq)));
                const std::string_view value = trimSpaces(item.substr(eq + 1));
                if (!seen.insert(key).second) return bad("'" + key + "' is given twice");
                if (key == "square" || key == "marker") {
                    auto length = parseLengthMm(value);
                    if (!length) return bad(key + ": " + length.error().message);
                    (key == "square" ? spec.square_mm : spec.marker_mm) = *length;
                } else if (key == "dict") {
                    spec.dictionary = std::string(value);
                } else {
                    return bad("unknown field '" + key + "' (use COLSxROWS, square=, marker=, dict=)");
                }
            }
            first = false;
            if (comma == std::string_view::npos) break;
            rest.remove_prefix(comma + 1);
        }
    }
    if (auto valid = validateBoard(spec); !valid) return bad(valid.error().message);
    return spec;
}

std::string formatBoardSpec(const BoardSpec& spec) {
    return "charuco:" + std::to_string(spec.squares_x) + "x" + std::to_string(spec.squares_y) +
           ",square=" + formatNumber("%g", spec.square_mm) + "mm,marker=" + formatNumber("%g", spec.marker_mm) +
           "mm,dict=" + spec.dictionary;
}

Expected<cv::Ptr<cv::aruco::CharucoBoard>> makeCharucoBoard(const BoardSpec& spec) {
    if (auto valid = validateBoard(spec); !valid) return valid.error();
    const auto dictionary = cv::aruco::getPredefinedDictionary(findDictionary(spec.dictionary)->id);
    return cv::aruco::CharucoBoard::create(spec.squares_x, spec.squares_y, static_cast<float>(spec.square_mm),
                                           static_cast<float>(spec.marker_mm), dictionary);
}

Expected<std::vector<InkRect>> boardInk(const BoardSpec& spec) {
    auto made = makeCharucoBoard(spec);
    if (!made) return made.error();
    const cv::aruco::CharucoBoard& board = **made;
    const double sq = spec.square_mm, m = spec.marker_mm;
    const int bits = board.dictionary->markerSize;
    const double cell = m / (bits + 2); // one-cell black border around the bits
    std::vector<InkRect> ink;
    std::set<std::pair<int, int>> marker_squares;
    for (std::size_t i = 0; i < board.objPoints.size(); ++i) {
        // Which square holds marker i; its outline is recomputed in double from the spec.
        const cv::Point3f& tl = board.objPoints[i][0];
        const int col = static_cast<int>(std::floor(tl.x / sq)), row = static_cast<int>(std::floor(tl.y / sq));
        marker_squares.emplace(col, row);
        const double x0 = col * sq + (sq - m) / 2, y0 = row * sq + (sq - m) / 2;
        ink.push_back({x0, y0, m, cell});
        ink.push_back({x0, y0 + m - cell, m, cell});
        ink.push_back({x0, y0 + cell, cell, m - 2 * cell});
        ink.push_back({x0 + m - cell, y0 + cell, cell, m - 2 * cell});
        const cv::Mat code = cv::aruco::Dictionary::getBitsFromByteList(
            board.dictionary->bytesList.rowRange(board.ids[i], board.ids[i] + 1), bits);
        for (int r = 0; r < bits; ++r) {
            for (int c = 0; c < bits;) {
                if (code.at<std::uint8_t>(r, c) != 0) { // 1 is white
                    ++c;
                    continue;
                }
                int end = c;
                while (end < bits && code.at<std::uint8_t>(r, end) == 0)
                    ++end;
                ink.push_back({x0 + (c + 1) * cell, y0 + (r + 1) * cell, (end - c) * cell, cell});
                c = end;
            }
        }
    }
    for (int row = 0; row < spec.squares_y; ++row) {
        for (int col = 0; col < spec.squares_x; ++col) {
            if (marker_squares.count({col, row}) == 0) ink.push_back({col * sq, row * sq, sq, sq});
        }
    }
    return ink;
}

std::string boardCaption(const BoardSpec& spec) {
    return "ChArUco board " + std::to_string(spec.squares_x) + "x" + std::to_string(spec.squares_y) + " squares of " +
           formatNumber("%.1f", spec.square_mm) + " mm, markers " + formatNumber("%.1f", spec.marker_mm) + " mm, " +
           spec.dictionary + ", " + std::to_string(spec.cornerCount()) + " inner corners, " +
           formatNumber("%.1f", spec.widthMm()) + " x " + formatNumber("%.1f", spec.heightMm()) + " mm, spec " +
           formatBoardSpec(spec);
}

Expected<BoardRaster> rasterizeBoard(const BoardSpec& spec, double px_per_mm, double margin_mm) {
    auto ink = boardInk(spec);
    if (!ink) return ink.error();
    if (!(std::isfinite(px_per_mm) && px_per_mm > 0)) return invalidArgument("the board's scale must be positive");
    if (!(std::isfinite(margin_mm) && margin_mm >= 0))
        return invalidArgument("the board's margin must not be negative");
    const double w = (spec.widthMm() + 2 * margin_mm) * px_per_mm, h = (spec.heightMm() + 2 * margin_mm) * px_per_mm;
    if (w > kMaxBoardRasterSide || h > kMaxBoardRasterSide) {
        return invalidArgument("a board raster of " + formatNumber("%.0f", w) + " x " + formatNumber("%.0f", h) +
                               " px is too large (at most " + std::to_string(kMaxBoardRasterSide) + " per side)");
    }
    const int bits = cv::aruco::getPredefinedDictionary(findDictionary(spec.dictionary)->id)->markerSize;
    const double cell_px = spec.marker_mm / (bits + 2) * px_per_mm;
    if (cell_px < marker::kMinRasterModulePx) {
        return invalidArgument("at " + formatNumber("%.3g", px_per_mm) + " px/mm a marker cell is " +
                               formatNumber("%.2f", cell_px) + " px, below " +
                               formatNumber("%.0f", marker::kMinRasterModulePx) + " px: raise the resolution");
    }
    auto gray = marker::rasterizeInk(shifted(std::move(*ink), margin_mm, margin_mm),
                                     {static_cast<int>(std::lround(w)), static_cast<int>(std::lround(h))}, px_per_mm);
    if (!gray) return gray.error();
    return BoardRaster{std::move(*gray), px_per_mm, margin_mm};
}

Expected<std::string> renderBoardSvg(const BoardSpec& spec, double margin_mm) {
    auto ink = boardInk(spec);
    if (!ink) return ink.error();
    if (!(std::isfinite(margin_mm) && margin_mm >= 0))
        return invalidArgument("the board's margin must not be negative");
    return marker::inkSvg(shifted(std::move(*ink), margin_mm, margin_mm), spec.widthMm() + 2 * margin_mm,
                          spec.heightMm() + 2 * margin_mm, boardCaption(spec));
}

Expected<std::vector<std::uint8_t>> renderBoardPdf(const BoardSpec& spec) {
    auto ink = boardInk(spec);
    if (!ink) return ink.error();
    constexpr double kA4Long = 297, kA4Short = 210, kMargin = 10, kCaptionBand = 36, kMinPageWidth = 150;
    const double w = spec.widthMm(), h = spec.heightMm();
    auto fits = [&](double page_w, double page_h) {
        return w + 2 * kMargin <= page_w && h + 2 * kMargin + kCaptionBand <= page_h;
    };
    double page_w = std::max(w + 2 * kMargin, kMinPageWidth), page_h = h + 2 * kMargin + kCaptionBand;
    if (fits(kA4Long, kA4Short)) {
        page_w = kA4Long;
        page_h = kA4Short;
    } else if (fits(kA4Short, kA4Long)) {
        page_w = kA4Short;
        page_h = kA4Long;
    }
    const double x0 = (page_w - w) / 2, y0 = kMargin;
    const std::string caption = boardCaption(spec);
    return marker::renderPdfPage(page_w, page_h, caption, [&](cairo_t* cr) -> Status {
        cairo_save(cr);
        cairo_translate(cr, x0, y0);
        cairo_set_source_rgb(cr, 0, 0, 0);
        marker::fillInk(cr, *ink);
        cairo_restore(cr);
        marker::drawCropMarks(cr, x0, y0, w, h);
        const double ry = y0 + h + 8;
        marker::drawRuler(cr, x0, ry, w,
                          "this line is " + formatNumber("%.1f", w) + " mm: the board's width, " +
                              std::to_string(spec.squares_x) + " squares of " + formatNumber("%.1f", spec.square_mm) +
                              " mm");
        const double text_w = page_w - 2 * kMargin;
        const double line_y = marker::drawWrappedText(cr, kMargin, ry + 12, text_w, caption);
        marker::drawWrappedText(cr, kMargin, line_y + 1, text_w,
                                "Print at 100% (actual size), no scaling, and measure a square, then glue the "
                                "print flat on a rigid board.");
        return Done{};
    });
}

} // namespace fima::calib
