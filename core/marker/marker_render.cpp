#include "core/marker/marker_render.hpp"

#include <zlib.h>

#include <algorithm>
#include <cmath>

#include <opencv2/imgcodecs.hpp>

#include "core/marker/print_page.hpp"

namespace fima::marker {
namespace {

std::string fmt(const char* f, double v) { return formatNumber(f, v); }

void appendU32(std::vector<std::uint8_t>& out, std::uint32_t v) {
    for (int shift = 24; shift >= 0; shift -= 8)
        out.push_back(static_cast<std::uint8_t>(v >> shift));
}

} // namespace

RasterGeometry rasterGeometry(const Marker& marker, double dpi) {
    RasterGeometry g;
    g.px_per_mm = dpi / 25.4;
    const int side = static_cast<int>(std::lround(marker.pageSideMm() * g.px_per_mm));
    g.width = side;
    g.height = side;
    return g;
}

cv::Point2d worldToPixel(const Marker& marker, const RasterGeometry& geometry, WorldPoint p) {
    const WorldPoint page = worldToPage(marker, p);
    // Cairo's pixel i covers [i, i+1); OpenCV puts the centre of pixel i at i.
    return {page.x * geometry.px_per_mm - 0.5, page.y * geometry.px_per_mm - 0.5};
}

Expected<cv::Mat> rasterize(const Marker& marker, double dpi, int max_side) {
    if (!(dpi >= kMinDpi && dpi <= kMaxDpi)) {
        return invalidArgument("dpi must be between " + fmt("%.0f", kMinDpi) + " and " + fmt("%.0f", kMaxDpi) +
                               " (got " + fmt("%g", dpi) + ")");
    }
    const RasterGeometry g = rasterGeometry(marker, dpi);
    const int limit = std::min(max_side, kMaxRasterSide);
    if (g.width > limit) {
        return invalidArgument("a raster of " + std::to_string(g.width) + " px per side is too large (at most " +
                               std::to_string(limit) + "): lower the dpi or the size, or take the SVG or PDF");
    }
    for (double module : {marker.dm_module_mm, marker.aruco_module_mm}) {
        if (module > 0 && module * g.px_per_mm < kMinRasterModulePx) {
            return invalidArgument("at " + fmt("%g", dpi) + " dpi a " + fmt("%.3g", module) + " mm module is " +
                                   fmt("%.2f", module * g.px_per_mm) + " px, below " + fmt("%.0f", kMinRasterModulePx) +
                                   " px: raise the dpi");
        }
    }
    return rasterizeInk(marker.ink, {g.width, g.height}, g.px_per_mm);
}

Expected<std::vector<std::uint8_t>> encodePng(const cv::Mat& gray, double dpi) {
    std::vector<std::uint8_t> png;
    if (gray.empty() || !cv::imencode(".png", gray, png)) return Error{Error::Code::Internal, "PNG encoding failed"};
    // PNG: 8-byte signature, then IHDR (4 length + 4 type + 13 data + 4 CRC); pHYs goes right after.
    constexpr std::size_t kAfterIhdr = 8 + 25;
    if (png.size() < kAfterIhdr) return Error{Error::Code::Internal, "PNG encoder output too short"};
    const auto pixels_per_metre = static_cast<std::uint32_t>(std::lround(dpi / 0.0254));
    std::vector<std::uint8_t> chunk;
    appendU32(chunk, 9);
    for (char c : {'p', 'H', 'Y', 's'})
        chunk.push_back(static_cast<std::uint8_t>(c));
    appendU32(chunk, pixels_per_metre);
    appendU32(chunk, pixels_per_metre);
    chunk.push_back(1); // unit: metre
    const auto crc = static_cast<std::uint32_t>(crc32(0L, chunk.data() + 4, static_cast<uInt>(chunk.size() - 4)));
    appendU32(chunk, crc);
    png.insert(png.begin() + static_cast<std::ptrdiff_t>(kAfterIhdr), chunk.begin(), chunk.end());
    return png;
}

std::string renderSvg(const Marker& marker) {
    const double side = marker.pageSideMm();
    return inkSvg(marker.ink, side, side, markerCaption(marker));
}

Expected<std::vector<std::uint8_t>> renderPdf(const Marker& marker) {
    constexpr double kA4W = 210, kA4H = 297, kMargin = 20, kCaptionBand = 30;
    const double side = marker.pageSideMm();
    const bool a4 = side + 2 * kMargin <= kA4W && side + 2 * kMargin + kCaptionBand <= kA4H;
    const double page_w = a4 ? kA4W : side + 2 * kMargin;
    const double page_h = a4 ? kA4H : side + 2 * kMargin + kCaptionBand;
    const double x0 = (page_w - side) / 2;
    const double y0 = kMargin + 10;
    const std::string caption = markerCaption(marker);
    return renderPdfPage(page_w, page_h, caption, [&](cairo_t* cr) -> Status {
        cairo_save(cr);
        cairo_translate(cr, x0, y0);
        cairo_set_source_rgb(cr, 0, 0, 0);
        fillInk(cr, marker.ink);
        cairo_restore(cr);
        drawCropMarks(cr, x0, y0, side, side);
        // A ruler as long as the marker's outer edge, to check the print's scale.
        const double size = marker.request.size_mm;
        const double ry = y0 + side + 10;
        drawRuler(cr, (page_w - size) / 2, ry, size,
                  "this line is " + fmt("%.1f", size) + " mm: the marker's black edge to edge");
        const double line_y = drawWrappedText(cr, kMargin, ry + 12, page_w - 2 * kMargin, caption);
        cairo_move_to(cr, kMargin, line_y + 1);
        cairo_show_text(cr, "Print at 100% (actual size), no scaling. Keep the white quiet zone around it clear.");
        return Done{};
    });
}

std::string markerCaption(const Marker& marker) {
    const auto& req = marker.request;
    std::string c = std::string(kindName(req.kind)) + " marker";
    if (!req.payload.empty()) c += " '" + req.payload + "'";
    if (req.kind == MarkerKind::Dah && marker.ids) {
        c += ", ids " + std::to_string(marker.ids->top_right) + " (top right) and " +
             std::to_string(marker.ids->bottom_left) + " (bottom left), K=" + std::to_string(req.id_count);
    }
    if (marker.aruco_id) c += ", tag36h10 id " + std::to_string(*marker.aruco_id);
    c += ", " + fmt("%.1f", req.size_mm) + " mm";
    if (!marker.data_matrices.empty()) {
        const int n = marker.data_matrices.front().modules.size();
        c += ", Data Matrix " + std::to_string(n) + "x" + std::to_string(n) + " at " +
             fmt("%.3f", marker.dm_module_mm) + " mm";
    }
    if (marker.aruco_module_mm > 0) c += ", ArUco modules " + fmt("%.2f", marker.aruco_module_mm) + " mm";
    return c;
}

} // namespace fima::marker
