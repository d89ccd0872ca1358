// Renders a Marker: exact vectors (SVG), print-ready PDF at physical size (cairo), and rasters
// (cairo, anti-aliased, so that every edge sits where the geometry says).
// Renderers return bytes; writing files is the caller's business.
// Thread-safety: reentrant.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/common/expected.hpp"
#include "core/marker/marker.hpp"

namespace fima::marker {

// DPI limits of rasters, and the smallest module a raster may have.
inline constexpr double kMinDpi = 50;
inline constexpr double kMaxDpi = 4800;
inline constexpr int kMaxRasterSide = 16384;
inline constexpr double kMinRasterModulePx = 2.0;

struct RasterGeometry {
    int width = 0;
    int height = 0;
    double px_per_mm = 0;
};

// Size of the raster of `marker` (quiet zone included) at `dpi`; the scale is exactly dpi/25.4
// px per mm and the side is rounded to whole pixels (the white margin takes the difference).
[[nodiscard]] RasterGeometry rasterGeometry(const Marker& marker, double dpi);

// Pixel coordinates of a world point in that raster, OpenCV's convention: the centre of pixel
// (0,0) is (0,0), so pixel (i,j) covers [i-0.5, i+0.5) x [j-0.5, j+0.5).
[[nodiscard]] cv::Point2d worldToPixel(const Marker& marker, const RasterGeometry& geometry, WorldPoint p);

// A grayscale raster (CV_8UC1, white 255, ink 0). Errors: dpi out of range, a raster of more
// than `max_side` px a side (at most kMaxRasterSide), or a module smaller than kMinRasterModulePx.
[[nodiscard]] Expected<cv::Mat> rasterize(const Marker& marker, double dpi, int max_side = kMaxRasterSide);

// A PNG of `gray` carrying its resolution (pHYs), so that it prints at the right size.
[[nodiscard]] Expected<std::vector<std::uint8_t>> encodePng(const cv::Mat& gray, double dpi);

// An SVG document whose width and height are the marker's physical size in millimetres.
[[nodiscard]] std::string renderSvg(const Marker& marker);

// A one-page PDF: the marker at its exact physical size, crop marks at the quiet zone's corners,
// a ruler as long as the marker's side to check the printer's scale, and a caption.
[[nodiscard]] Expected<std::vector<std::uint8_t>> renderPdf(const Marker& marker);

// One line describing the marker: kind, payload, ids, size, symbol size and modules.
[[nodiscard]] std::string markerCaption(const Marker& marker);

} // namespace fima::marker
