#include <gtest/gtest.h>

#include <opencv2/aruco.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/marker/marker.hpp"
#include "core/marker/marker_layout.hpp"
#include "core/marker/marker_render.hpp"

using namespace fima::marker;

namespace {
Marker dahMarker() {
    MarkerRequest r;
    r.payload = "DAH-pattern";
    return buildMarker(r).value();
}

std::uint32_t readU32(const std::vector<std::uint8_t>& b, std::size_t at) {
    return (std::uint32_t{b[at]} << 24) | (std::uint32_t{b[at + 1]} << 16) | (std::uint32_t{b[at + 2]} << 8) |
           b[at + 3];
}
} // namespace

// The layout's pixel corners match the rendered image within 0.5 px, measured on the image with
// sub-pixel corner refinement: the ArUco outlines, the finder boxes' outer and inner squares.
TEST(MarkerLayout, PixelCornersMatchTheRaster) {
    const Marker m = dahMarker();
    for (double dpi : {150.0, 300.0, 457.0}) {
        SCOPED_TRACE("dpi " + std::to_string(dpi));
        const cv::Mat gray = rasterize(m, dpi).value();
        const RasterGeometry g = rasterGeometry(m, dpi);
        const auto layout = layoutJson(m, &g);
        cv::Mat bw;
        cv::threshold(gray, bw, 127, 255, cv::THRESH_BINARY_INV);
        std::vector<std::vector<cv::Point>> contours;
        cv::findContours(bw, contours, cv::RETR_LIST, cv::CHAIN_APPROX_SIMPLE);
        int matched = 0;
        for (const char* name : {"aruco_top_right", "aruco_bottom_left", "box_top_left", "box_bottom_right",
                                 "box_top_left_inner", "box_bottom_right_inner"}) {
            std::vector<cv::Point2f> want;
            for (const auto& c : layout["corners_px"][name])
                want.emplace_back(c[0].get<float>(), c[1].get<float>());
            const double want_area = cv::contourArea(want);
            for (const auto& contour : contours) {
                std::vector<cv::Point> poly;
                cv::approxPolyDP(contour, poly, 0.02 * cv::arcLength(contour, true), true);
                if (poly.size() != 4 || std::abs(cv::contourArea(poly) - want_area) > 0.05 * want_area) continue;
                std::vector<cv::Point2f> found(poly.begin(), poly.end());
                if (cv::norm((found[0] + found[2]) * 0.5 - (want[0] + want[2]) * 0.5) > 3) continue;
                const int win = std::max(2, static_cast<int>(m.aruco_module_mm * g.px_per_mm / 4));
                cv::cornerSubPix(gray, found, {win, win}, {-1, -1},
                                 {cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 0.001});
                for (const auto& w : want) {
                    double best = 1e9;
                    for (const auto& f : found)
                        best = std::min(best, cv::norm(f - w));
                    EXPECT_LE(best, 0.5) << name;
                }
                ++matched;
                break;
            }
        }
        EXPECT_EQ(matched, 6);
    }
}

TEST(MarkerRender, RasterSizeAndScaleFollowTheDpi) {
    const Marker m = dahMarker();
    const RasterGeometry g = rasterGeometry(m, 600);
    EXPECT_NEAR(g.px_per_mm, 600 / 25.4, 1e-12);
    EXPECT_EQ(g.width, static_cast<int>(std::lround(m.pageSideMm() * 600 / 25.4)));
    const cv::Mat gray = rasterize(m, 600).value();
    EXPECT_EQ(gray.cols, g.width);
    EXPECT_EQ(gray.type(), CV_8UC1);
    // The quiet zone is white, the top-right ArUco's border black.
    EXPECT_EQ(gray.at<uchar>(5, 5), 255);
    const cv::Point2d tr = worldToPixel(m, g, {8.0 * 50 / 17, 8.0 * 50 / 17});
    EXPECT_EQ(gray.at<uchar>(static_cast<int>(tr.y), static_cast<int>(tr.x)), 0);
}

TEST(MarkerRender, RefusesUnusableRasters) {
    const Marker m = dahMarker();
    EXPECT_FALSE(rasterize(m, 10).ok());
    EXPECT_FALSE(rasterize(m, 100000).ok());
    MarkerRequest r;
    r.payload = "abcdefghijklmnop"; // 18x18 at 0.936 mm: 1.84 px at 50 dpi
    auto small = rasterize(buildMarker(r).value(), 50);
    ASSERT_FALSE(small.ok());
    EXPECT_NE(small.error().message.find("raise the dpi"), std::string::npos);
}

TEST(MarkerRender, PngCarriesItsDpiAndDecodes) {
    const Marker m = dahMarker();
    const cv::Mat gray = rasterize(m, 600).value();
    const auto png = encodePng(gray, 600).value();
    ASSERT_GT(png.size(), 60u);
    EXPECT_EQ(std::string(png.begin() + 37, png.begin() + 41), "pHYs");
    EXPECT_EQ(readU32(png, 41), 23622u); // 600 dpi = 23622 px per metre
    EXPECT_EQ(png[49], 1);
    const cv::Mat back = cv::imdecode(png, cv::IMREAD_UNCHANGED);
    ASSERT_EQ(back.type(), CV_8UC1);
    EXPECT_EQ(cv::norm(back, gray, cv::NORM_INF), 0);
}

TEST(MarkerRender, SvgIsSizedInMillimetres) {
    const Marker m = dahMarker();
    const std::string svg = renderSvg(m);
    EXPECT_EQ(svg.rfind("<?xml", 0), 0u);
    EXPECT_NE(svg.find("width=\"55.8824mm\""), std::string::npos);
    EXPECT_NE(svg.find("viewBox=\"0 0 55.8824 55.8824\""), std::string::npos);
    EXPECT_NE(svg.find("<title>dah marker 'DAH-pattern', ids 134 (top right) and 479 (bottom left)"),
              std::string::npos);
    EXPECT_NE(svg.find("</svg>"), std::string::npos);
    MarkerRequest r;
    r.payload = "<a&b>";
    const std::string escaped = renderSvg(buildMarker(r).value());
    EXPECT_NE(escaped.find("'&lt;a&amp;b&gt;'"), std::string::npos);
}

TEST(MarkerRender, PdfIsOneA4Page) {
    const auto pdf = renderPdf(dahMarker()).value();
    const std::string s(pdf.begin(), pdf.end());
    EXPECT_EQ(s.rfind("%PDF-", 0), 0u);
    EXPECT_NE(s.find("/MediaBox [ 0 0 595.27"), std::string::npos); // A4 is 595.28 x 841.89 pt
    EXPECT_NE(s.find("/Count 1"), std::string::npos);
    EXPECT_NE(s.find("%%EOF"), std::string::npos);
    MarkerRequest r;
    r.payload = "big";
    r.size_mm = 300; // does not fit A4: a page of its own size plus margins
    const auto big = renderPdf(buildMarker(r).value()).value();
    EXPECT_EQ(std::string(big.begin(), big.end()).find("/MediaBox [ 0 0 595.27"), std::string::npos);
}
