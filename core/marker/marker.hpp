// The printable markers: the DAH pattern and the three comparison markers of the paper's Table 1,
// as exact geometry (docs/dah-pattern.md). buildMarker() turns a request into a Marker: its ink as
// rectangles in millimetres, and the world coordinates of every corner a detector looks for.
// Thread-safety: pure functions over value types; reentrant.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/expected.hpp"
#include "core/marker/datamatrix_writer.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/marker/module_grid.hpp"

namespace fima::marker {

enum class MarkerKind {
    Dah,           // the DataMatrix-ArUco-Hybrid pattern
    Aruco,         // one tag36h10 marker
    DataMatrix,    // one bare Data Matrix
    DataMatrixBox, // one Data Matrix in its finder box (a DAH's DM region on its own)
};
[[nodiscard]] std::string_view kindName(MarkerKind kind);
[[nodiscard]] std::optional<MarkerKind> parseKind(std::string_view name);

// The DAH geometry on its grid of units a = side / 17 (docs/dah-pattern.md §2).
namespace dah {
inline constexpr int kGridUnits = 17;             // pattern side, in units
inline constexpr int kCellUnits = 8;              // side of each of the four sub-markers
inline constexpr int kGapUnits = 1;               // white gap between the cells
inline constexpr double kBoxThicknessUnits = 0.5; // black finder box around each Data Matrix
inline constexpr int kDmQuietModules = 2;         // white between finder box and symbol, in DM modules
inline constexpr double kQuietZoneUnits = 1.0;    // white margin around the whole pattern
inline constexpr char kTopLeftPrefix = '%';
inline constexpr char kBottomRightPrefix = '&';
} // namespace dah

// The default smallest module the generator accepts: about 2 px at 250 mm through the paper's
// 93° 1280x720 camera, the far end of the docking range.
inline constexpr double kDefaultMinModuleMm = 0.9;

struct MarkerRequest {
    MarkerKind kind = MarkerKind::Dah;
    std::string payload;            // UTF-8; required for Dah, DataMatrix, DataMatrixBox
    std::optional<int> aruco_id;    // Aruco only; without it the id is CRC32(payload) mod K
    double size_mm = 50.0;          // outer edge of the marker (its quiet zone lies outside)
    int id_count = kDefaultIdCount; // K
    double min_module_mm = kDefaultMinModuleMm;
};

// A point in the marker's world frame: millimetres, origin at the centre, x right, y up.
struct WorldPoint {
    double x = 0;
    double y = 0;
};
// Four corners in the order top-left, top-right, bottom-right, bottom-left as printed
// (OpenCV's ArUco corner order).
using Quad = std::array<WorldPoint, 4>;

struct NamedQuad {
    std::string name; // e.g. "pattern", "aruco_top_right", "box_top_left", "dm_top_left"
    Quad corners;
};

// A black rectangle on the page: millimetres from the top-left of the quiet zone, y down.
struct InkRect {
    double x = 0;
    double y = 0;
    double width = 0;
    double height = 0;
};

// A Data Matrix as placed on the marker.
struct PlacedDataMatrix {
    std::string name; // "dm_top_left", "dm_bottom_right" or "dm"
    std::string text; // what it encodes (with the DAH prefix)
    ModuleGrid modules;
    int data_codewords = 0;
};

struct Marker {
    MarkerRequest request;
    std::optional<MarkerIds> ids; // Dah (both ids) and Aruco from a payload
    std::optional<int> aruco_id;  // Aruco: the id drawn
    double quiet_zone_mm = 0;     // white margin drawn around the marker
    double dm_module_mm = 0;      // 0 where there is no Data Matrix
    double aruco_module_mm = 0;   // 0 where there is no ArUco
    std::vector<PlacedDataMatrix> data_matrices;
    std::vector<NamedQuad> quads; // world corners of everything a detector looks for
    std::vector<InkRect> ink;     // non-overlapping; their union is the printed black

    [[nodiscard]] double pageSideMm() const { return request.size_mm + 2 * quiet_zone_mm; }
    [[nodiscard]] const NamedQuad* quad(std::string_view name) const;
};

// Validates `request` and builds the marker. Errors: InvalidArgument (empty or invalid payload,
// bad K or id, size not positive, a module below request.min_module_mm), CapacityExceeded
// (the payload needs a symbol whose modules would be smaller than the minimum).
[[nodiscard]] Expected<Marker> buildMarker(const MarkerRequest& request);

// The two Data Matrix symbols a DAH of `payload` carries, as buildMarker prints them: the top-left
// one holding "%" + payload and the bottom-right one "&" + payload, at one common square size
// (the larger of the two smallest). Errors: CapacityExceeded (no square size holds them).
[[nodiscard]] Expected<std::array<DataMatrixSymbol, 2>> dahDataMatrixSymbols(std::string_view payload);

// What a DAH of `size_mm` holds when no module may be smaller than `min_module_mm`.
struct DahCapacity {
    int symbol_size = 0;    // largest square Data Matrix that fits (0: none does)
    int data_codewords = 0; // its data codewords
    int ascii_chars = 0;    // printable ASCII characters that always fit (prefix counted)
    int utf8_bytes = 0;     // bytes of any UTF-8 text that always fit (Base256 worst case)
    double module_mm = 0;   // Data Matrix module at that symbol size
};
[[nodiscard]] DahCapacity dahCapacity(double size_mm, double min_module_mm = kDefaultMinModuleMm);

// Data Matrix module of a DAH of `size_mm` holding an n x n symbol.
[[nodiscard]] double dahDataMatrixModuleMm(double size_mm, int symbol_size);

// Converts a world point to page millimetres (origin at the top-left of the quiet zone, y down).
[[nodiscard]] WorldPoint worldToPage(const Marker& marker, WorldPoint p);

} // namespace fima::marker
