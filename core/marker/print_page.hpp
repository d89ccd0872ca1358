// Cairo helpers shared by everything FiMa prints (DAH patterns, comparison markers, calibration
// boards): ink rectangles filled as one union, grey rasters at an exact scale, and one-page PDFs
// drawn in millimetres with crop marks, a scale ruler and a wrapped caption.
// Internal to core/ (links cairo privately). Thread-safety: reentrant.
#pragma once

#include <cairo.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/common/expected.hpp"
#include "core/marker/marker.hpp"

namespace fima::marker {

struct CairoSurfaceDeleter {
    void operator()(cairo_surface_t* s) const { cairo_surface_destroy(s); }
};
struct CairoContextDeleter {
    void operator()(cairo_t* c) const { cairo_destroy(c); }
};
using CairoSurface = std::unique_ptr<cairo_surface_t, CairoSurfaceDeleter>;
using CairoContext = std::unique_ptr<cairo_t, CairoContextDeleter>;

// Fills the union of `ink` (current user units) in one operation: anti-aliasing then covers each
// pixel by the true area of ink in it, with no seams where rectangles touch.
void fillInk(cairo_t* cr, const std::vector<InkRect>& ink);

// A white page of `size` px with `ink` (mm from the page's top-left, y down) in black at
// `px_per_mm`: CV_8UC1, white 255, ink 0, anti-aliased. Errors: cairo cannot make the surface.
[[nodiscard]] Expected<cv::Mat> rasterizeInk(const std::vector<InkRect>& ink, cv::Size size, double px_per_mm);

// An SVG document `width_mm` x `height_mm` with `ink` in black on white, titled `title`.
[[nodiscard]] std::string inkSvg(const std::vector<InkRect>& ink, double width_mm, double height_mm,
                                 const std::string& title);

// A one-page PDF `width_mm` x `height_mm`; `draw` paints it in millimetres (y down) and may
// return an error. Errors: cairo fails, or `draw`'s error.
[[nodiscard]] Expected<std::vector<std::uint8_t>>
renderPdfPage(double width_mm, double height_mm, const std::string& title, const std::function<Status(cairo_t*)>& draw);

// Short hairlines outside each corner of the rectangle (x, y, width, height), in mm.
void drawCropMarks(cairo_t* cr, double x, double y, double width, double height);

// A horizontal line `length` mm long from (x, y) with end ticks, and `label` 6 mm below it.
void drawRuler(cairo_t* cr, double x, double y, double length, const std::string& label);

// Selects the caption font (sans-serif, 3 mm).
void useCaptionFont(cairo_t* cr);

// Writes `text` from (x, y) in lines no wider than `width` mm, broken after ", ", 4.5 mm apart;
// returns the y of the line after the last.
double drawWrappedText(cairo_t* cr, double x, double y, double width, const std::string& text);

// "%.1f"-style formatting of one number.
[[nodiscard]] std::string formatNumber(const char* format, double value);

} // namespace fima::marker
