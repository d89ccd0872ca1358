// Printed markers must be readable by standard tools: every rendered DAH's Data Matrix regions
// decode with ZXing, its ArUco cells with OpenCV's stock dictionary and with libapriltag 3.
#include <gtest/gtest.h>

#include <random>

#include <opencv2/imgproc.hpp>

#include "core/marker/marker.hpp"
#include "core/marker/marker_layout.hpp"
#include "core/marker/marker_render.hpp"
#include "tests/support/peers.hpp"

using namespace fima::marker;

namespace {

std::array<cv::Point2d, 4> pixelQuad(const nlohmann::json& layout, const std::string& name) {
    std::array<cv::Point2d, 4> q;
    const auto& c = layout.at("corners_px").at(name);
    for (std::size_t k = 0; k < 4; ++k)
        q[k] = {c[k][0].get<double>(), c[k][1].get<double>()};
    return q;
}

double worstCornerError(const std::array<cv::Point2d, 4>& a, const std::array<cv::Point2d, 4>& b) {
    double worst = 0;
    for (std::size_t k = 0; k < 4; ++k)
        worst = std::max(worst, cv::norm(a[k] - b[k]));
    return worst;
}

// The tag of `tags` whose centre is nearest that of `quad`.
const fima::test::PeerTag* nearest(const std::vector<fima::test::PeerTag>& tags, const std::array<cv::Point2d, 4>& q) {
    const cv::Point2d centre = (q[0] + q[2]) * 0.5;
    const fima::test::PeerTag* best = nullptr;
    for (const auto& t : tags) {
        if (!best || cv::norm((t.corners[0] + t.corners[2]) * 0.5 - centre) <
                         cv::norm((best->corners[0] + best->corners[2]) * 0.5 - centre)) {
            best = &t;
        }
    }
    return best;
}

// Renders the DAH of `payload` and reads it with the three standard decoders.
void expectReadable(const std::string& payload, double size_mm, double dpi) {
    SCOPED_TRACE("payload '" + payload + "' at " + std::to_string(size_mm) + " mm");
    MarkerRequest req;
    req.payload = payload;
    req.size_mm = size_mm;
    auto built = buildMarker(req);
    ASSERT_TRUE(built.ok()) << built.error().message;
    const Marker& m = *built;
    const cv::Mat gray = rasterize(m, dpi).value();
    const RasterGeometry g = rasterGeometry(m, dpi);
    const nlohmann::json layout = layoutJson(m, &g, "x.png");

    // Data Matrix: a centred, axis-aligned crop of each symbol with one module of its quiet zone
    // (ZXing's pure mode mis-sizes anti-aliased modules of a non-integer pixel pitch: use its detector).
    const double module_px = m.dm_module_mm * g.px_per_mm;
    for (const auto& [name, prefix] : {std::pair{"dm_top_left", "%"}, std::pair{"dm_bottom_right", "&"}}) {
        const auto q = pixelQuad(layout, name);
        const cv::Rect crop(
            cv::Point(static_cast<int>(q[0].x - module_px), static_cast<int>(q[0].y - module_px)),
            cv::Point(static_cast<int>(q[2].x + module_px + 1), static_cast<int>(q[2].y + module_px + 1)));
        EXPECT_EQ(fima::test::zxingDecode(gray(crop).clone(), false), prefix + payload) << name;
    }

    // ArUco: both ids, each in its cell, from both peers.
    const int tr = m.ids->top_right, bl = m.ids->bottom_left;
    const auto q_tr = pixelQuad(layout, "aruco_top_right"), q_bl = pixelQuad(layout, "aruco_bottom_left");
    for (const auto& [peer, tags, tolerance] :
         {std::tuple{"OpenCV stock DICT_APRILTAG_36h10", fima::test::opencvStockTag36h10(gray), 0.5},
          std::tuple{"libapriltag tag36h10", fima::test::apriltagTag36h10(gray), 1.0}}) {
        ASSERT_EQ(tags.size(), 2u) << peer << " must find exactly the two ArUco cells";
        const auto* at_tr = nearest(tags, q_tr);
        const auto* at_bl = nearest(tags, q_bl);
        ASSERT_NE(at_tr, at_bl) << peer;
        EXPECT_EQ(at_tr->id, tr) << peer;
        EXPECT_EQ(at_bl->id, bl) << peer;
        EXPECT_LE(worstCornerError(at_tr->corners, q_tr), tolerance) << peer << " top-right corners";
        EXPECT_LE(worstCornerError(at_bl->corners, q_bl), tolerance) << peer << " bottom-left corners";
    }
}

// A random UTF-8 text of at most `max_bytes` bytes, mixing 1- to 4-byte characters.
std::string randomUtf8(std::mt19937& rng, int max_bytes) {
    static const std::vector<std::string> pool = {"a",
                                                  "Z",
                                                  "7",
                                                  " ",
                                                  "-",
                                                  "\xC3\xA4",
                                                  "\xC3\x9F",
                                                  "\xC3\xA9",
                                                  "\xE2\x82\xAC",
                                                  "\xE4\xB8\xAD",
                                                  "\xE6\x96\x87",
                                                  "\xE3\x81\x82",
                                                  "\xF0\x9F\x98\x80",
                                                  "\xF0\x9F\x9A\x97"};
    std::uniform_int_distribution<std::size_t> pick(0, pool.size() - 1);
    std::string s;
    const int target = std::uniform_int_distribution<int>(1, max_bytes)(rng);
    while (static_cast<int>(s.size()) < target) {
        const std::string& c = pool[pick(rng)];
        if (static_cast<int>(s.size() + c.size()) > max_bytes) break;
        s += c;
    }
    if (s.empty()) s = "x";
    return s;
}

std::string randomAscii(std::mt19937& rng, int max_chars) {
    const int n = std::uniform_int_distribution<int>(1, max_chars)(rng);
    std::uniform_int_distribution<int> printable(0x20, 0x7E);
    std::string s;
    for (int i = 0; i < n; ++i)
        s += static_cast<char>(printable(rng));
    return s;
}

} // namespace

TEST(MarkerRoundTrip, PaperTestVector) { expectReadable("DAH-pattern", 50, 300); }

TEST(MarkerRoundTrip, TwoHundredRandomPayloadsUpToCapacity) {
    std::mt19937 rng(20231213);
    // Half at the paper's 50 mm, half at 100 mm where longer payloads fit.
    const DahCapacity c50 = dahCapacity(50), c100 = dahCapacity(100);
    ASSERT_GT(c50.ascii_chars, 0);
    int longest_ascii = 0, longest_utf8 = 0;
    for (int i = 0; i < 200; ++i) {
        const bool big = i % 2 == 1;
        const DahCapacity& cap = big ? c100 : c50;
        std::string p;
        if (i % 4 < 2) {
            // Every length from 1 to capacity comes up: the first cases walk down from the top.
            p = i < 8 ? std::string(static_cast<std::size_t>(cap.ascii_chars - i / 2), 'K')
                      : randomAscii(rng, cap.ascii_chars);
            longest_ascii = std::max(longest_ascii, static_cast<int>(p.size()));
        } else {
            p = randomUtf8(rng, cap.utf8_bytes);
            longest_utf8 = std::max(longest_utf8, static_cast<int>(p.size()));
        }
        expectReadable(p, big ? 100 : 50, big ? 200 : 300);
        if (HasFatalFailure() || HasFailure()) return;
    }
    EXPECT_EQ(longest_ascii, c100.ascii_chars);
    EXPECT_GE(longest_utf8, c100.utf8_bytes - 3);
}
