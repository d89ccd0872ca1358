// ChArUco calibration boards: a chessboard whose white squares hold ArUco markers, so that every
// chessboard corner seen is identified even when the board is partly out of view (OpenCV 4.6
// contrib's cv::aruco::CharucoBoard layout: square (0,0) at the top left is black, markers fill
// the white squares row by row with the dictionary's first ids).
// The board's frame: origin at the chessboard's top-left corner, x right, y down, millimetres.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/aruco/charuco.hpp>
#include <opencv2/core.hpp>

#include "core/common/expected.hpp"
#include "core/marker/marker.hpp"

namespace fima::calib {

// What a board is; written as a spec string (docs/calibration.md):
//   charuco[:COLSxROWS][,square=LENGTH][,marker=LENGTH][,dict=NAME]
// e.g. "charuco:9x6,square=25mm,marker=18mm,dict=DICT_5X5_100" (the default: 225 x 150 mm, fits
// A4 landscape with its caption). Lengths take mm, cm or in (bare numbers are mm).
struct BoardSpec {
    int squares_x = 9; // squares across
    int squares_y = 6; // squares down
    double square_mm = 25;
    double marker_mm = 18;
    std::string dictionary = "DICT_5X5_100"; // an OpenCV predefined dictionary, by its enum name

    [[nodiscard]] double widthMm() const { return squares_x * square_mm; }
    [[nodiscard]] double heightMm() const { return squares_y * square_mm; }
    [[nodiscard]] int markerCount() const { return squares_x * squares_y / 2; }
    [[nodiscard]] int cornerCount() const { return (squares_x - 1) * (squares_y - 1); }
};

// Limits a spec must respect.
inline constexpr int kMinSquares = 3;
inline constexpr int kMaxSquares = 40;
inline constexpr double kMinMarkerRatio = 0.5; // marker side / square side
inline constexpr double kMaxMarkerRatio = 0.9;
inline constexpr double kMaxBoardSideMm = 2000;

// Parses a spec string; fields left out keep BoardSpec's defaults. Errors: no "charuco" prefix, an
// unknown or repeated field, a malformed count or length, or a spec that fails validateBoard().
[[nodiscard]] Expected<BoardSpec> parseBoardSpec(std::string_view text);

// The canonical spec string of `spec` (every field written; parseBoardSpec reads it back).
[[nodiscard]] std::string formatBoardSpec(const BoardSpec& spec);

// Errors: squares out of [kMinSquares, kMaxSquares], a board side over kMaxBoardSideMm, a marker
// outside [kMinMarkerRatio, kMaxMarkerRatio] of the square, an unknown dictionary, or more
// markers than the dictionary holds.
[[nodiscard]] Status validateBoard(const BoardSpec& spec);

// The names of the dictionaries a spec may use (OpenCV 4.6's predefined ones).
[[nodiscard]] const std::vector<std::string>& dictionaryNames();

// OpenCV's board object for `spec` (in millimetres). Errors: validateBoard()'s.
[[nodiscard]] Expected<cv::Ptr<cv::aruco::CharucoBoard>> makeCharucoBoard(const BoardSpec& spec);

// The board's black as rectangles in its frame (mm): the black squares, and each marker's black
// border and black cells. Errors: validateBoard()'s.
[[nodiscard]] Expected<std::vector<marker::InkRect>> boardInk(const BoardSpec& spec);

// One line describing the board: squares, sizes, dictionary, corner count and its spec.
[[nodiscard]] std::string boardCaption(const BoardSpec& spec);

// A raster of the board with `margin_mm` of white around it, at exactly `px_per_mm`; the board's
// frame point (x, y) mm is at pixel ((x + margin) * px_per_mm - 0.5, (y + margin) * px_per_mm -
// 0.5) (OpenCV's convention: the centre of pixel (0,0) is (0,0)).
struct BoardRaster {
    cv::Mat image; // CV_8UC1, white 255, ink 0
    double px_per_mm = 0;
    double margin_mm = 0;
};
inline constexpr int kMaxBoardRasterSide = 16384;
// Errors: validateBoard()'s, a scale that is not positive and finite, a negative margin, or a
// raster over kMaxBoardRasterSide px per side, or a marker cell below 2 px.
[[nodiscard]] Expected<BoardRaster> rasterizeBoard(const BoardSpec& spec, double px_per_mm, double margin_mm);

// An SVG of the board at its physical size, with `margin_mm` of white around it.
[[nodiscard]] Expected<std::string> renderBoardSvg(const BoardSpec& spec, double margin_mm = 10);

// A one-page PDF: the board at its exact physical size (A4 landscape or portrait when it fits with
// its caption, a page of its own size otherwise), crop marks at its corners, a ruler as long as its
// width, and a caption with the spec to pass to `fima calibrate`.
[[nodiscard]] Expected<std::vector<std::uint8_t>> renderBoardPdf(const BoardSpec& spec);

} // namespace fima::calib
