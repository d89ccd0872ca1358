// The registry symbol match (core/detect/datamatrix/dm_registry.hpp, ReadBy::RegistrySymbol) and its
// false-read analysis: a symbol that kept enough of its error-correction codewords (8 of 14
// with 2000 payloads) names its registered payload; one fewer does not; a payload one character
// off, two registered symbols close together, and random codewords never match; in rendered
// frames a pattern whose symbols an occluder broke and whose ArUco markers are hidden reads by
// the registry, and not without it, nor when only a payload one character off is registered.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include <opencv2/imgproc.hpp>

#include "core/detect/dah/marker_registry.hpp"
#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/detect/datamatrix/dm_registry.hpp"
#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"

using namespace fima;
using detect::MarkerRegistry;

namespace {

// `extra` and 2000 random payloads (a plant's list).
std::shared_ptr<const MarkerRegistry> registryWith(const std::vector<std::string>& extra) {
    std::mt19937 rng(99);
    std::vector<std::string> payloads = extra;
    for (int i = 0; i < 2000; ++i)
        payloads.push_back("ST-" + std::to_string(rng() % 100000000));
    return std::make_shared<const MarkerRegistry>(MarkerRegistry::build(payloads, marker::kDefaultIdCount).value());
}

std::size_t indexOf(const MarkerRegistry& r, const std::string& payload) {
    const auto& p = r.payloads();
    return static_cast<std::size_t>(std::lower_bound(p.begin(), p.end(), payload) - p.begin());
}

// The registered codewords of `payload`'s top-left symbol with every data codeword and all but
// `right_ecc` error-correction codewords replaced by other values.
std::vector<std::uint8_t> damaged(const MarkerRegistry& r, const std::string& payload, int right_ecc) {
    const auto& s = r.symbolsOf(indexOf(r, payload));
    std::vector<std::uint8_t> cw = s.codewords[0];
    for (std::size_t i = 0; i < cw.size(); ++i) {
        if (static_cast<int>(i) >= s.data_codewords + right_ecc) cw[i] = static_cast<std::uint8_t>(cw[i] ^ 0x5A);
        if (static_cast<int>(i) < s.data_codewords) cw[i] = static_cast<std::uint8_t>(cw[i] ^ 0x33);
    }
    return cw;
}

int eccOf(const MarkerRegistry::SymbolCodewords& s) {
    return static_cast<int>(s.codewords[0].size()) - s.data_codewords;
}

} // namespace

TEST(DmRegistry, TheRegistryHoldsTheSymbolsTheGeneratorPrints) {
    const auto r = registryWith({"DAH-pattern", "STATION-0042/DOCK"});
    for (const std::string payload : {"DAH-pattern", "STATION-0042/DOCK"}) {
        const auto& s = r->symbolsOf(indexOf(*r, payload));
        const auto symbols = marker::dahDataMatrixSymbols(payload).value();
        EXPECT_EQ(s.size, symbols[0].modules.size());
        EXPECT_EQ(s.data_codewords, symbols[0].data_codewords);
        std::vector<std::uint8_t> tl, br;
        ASSERT_TRUE(detect::readDmCodewords(symbols[0].modules, tl));
        ASSERT_TRUE(detect::readDmCodewords(symbols[1].modules, br));
        EXPECT_EQ(s.codewords[0], tl);
        EXPECT_EQ(s.codewords[1], br);
        EXPECT_NE(tl, br);
    }
    EXPECT_EQ(r->symbolsOf(indexOf(*r, "DAH-pattern")).size, 16);       // 12 data + 12 error correction
    EXPECT_EQ(r->symbolsOf(indexOf(*r, "STATION-0042/DOCK")).size, 18); // 18 + 14
    // 2000 payloads, two symbols each: 8 of 12 or of 14, 9 of 18; 10x10 and 12x12 symbols never.
    EXPECT_EQ(detect::minEccMatches(12, 4000), 8);
    EXPECT_EQ(detect::minEccMatches(14, 4000), 8);
    EXPECT_EQ(detect::minEccMatches(18, 4000), 9);
    EXPECT_EQ(detect::minEccMatches(7, 4000), 8);
    EXPECT_EQ(detect::minEccMatches(14, 2), 7); // a registry of one payload needs fewer
}

TEST(DmRegistry, EnoughErrorCorrectionCodewordsNameThePayloadOneFewerDoNot) {
    const auto r = registryWith({"DAH-pattern", "STATION-0042/DOCK"});
    for (const std::string payload : {"DAH-pattern", "STATION-0042/DOCK"}) {
        SCOPED_TRACE(payload);
        const auto& s = r->symbolsOf(indexOf(*r, payload));
        const int need = detect::minEccMatches(eccOf(s), 2 * r->size());
        const auto m = detect::matchRegisteredSymbol(damaged(*r, payload, need), s.size, *r);
        ASSERT_TRUE(m);
        EXPECT_EQ(r->payloads()[m->index], payload);
        EXPECT_TRUE(m->top_left);
        EXPECT_EQ(m->ecc_matches, need);
        EXPECT_EQ(m->ecc_codewords, eccOf(s));
        EXPECT_LE(m->runner_up, 2);
        EXPECT_FALSE(detect::matchRegisteredSymbol(damaged(*r, payload, need - 1), s.size, *r));
        // The bottom-right symbol names it too, as the bottom-right one.
        const auto br = detect::matchRegisteredSymbol(s.codewords[1], s.size, *r);
        ASSERT_TRUE(br);
        EXPECT_FALSE(br->top_left);
        EXPECT_EQ(br->ecc_matches, eccOf(s));
        // Another size is not compared.
        EXPECT_FALSE(detect::matchRegisteredSymbol(s.codewords[1], s.size + 2, *r));
    }
}

TEST(DmRegistry, APayloadOneCharacterOffNeverMatches) {
    // The print says DAH-pattern; the registry holds payloads one character off but not it.
    const auto with = registryWith({"DAH-pattern"});
    const auto& s = with->symbolsOf(indexOf(*with, "DAH-pattern"));
    const auto without = registryWith({"DAH-patterm", "DAH-patterN", "DAH-pattern2", "dAH-pattern"});
    for (std::size_t k = 0; k < 2; ++k) {
        EXPECT_TRUE(detect::matchRegisteredSymbol(s.codewords[k], s.size, *with));
        EXPECT_FALSE(detect::matchRegisteredSymbol(s.codewords[k], s.size, *without));
    }
    // Reed-Solomon's distance: one data codeword apart, no error-correction codeword agrees.
    const auto& off = without->symbolsOf(indexOf(*without, "DAH-patterm"));
    ASSERT_EQ(off.codewords[0].size(), s.codewords[0].size());
    int data_same = 0, ecc_same = 0;
    for (std::size_t i = 0; i < s.codewords[0].size(); ++i) {
        const bool same = off.codewords[0][i] == s.codewords[0][i];
        (static_cast<int>(i) < s.data_codewords ? data_same : ecc_same) += same ? 1 : 0;
    }
    EXPECT_EQ(data_same, s.data_codewords - 1);
    EXPECT_EQ(ecc_same, 0);
}

TEST(DmRegistry, TwoRegisteredSymbolsCloseTogetherAreRefused) {
    const auto r = registryWith({"DAH-pattern", "STATION-7"});
    const auto& a = r->symbolsOf(indexOf(*r, "DAH-pattern"));
    const auto& b = r->symbolsOf(indexOf(*r, "STATION-7"));
    ASSERT_EQ(a.size, b.size);
    ASSERT_EQ(eccOf(a), 12);
    // 8 error-correction codewords from one, 4 from the other: the second is too close.
    std::vector<std::uint8_t> mix = a.codewords[0];
    for (std::size_t i = 12 + 8; i < 24; ++i)
        mix[i] = b.codewords[0][i];
    EXPECT_FALSE(detect::matchRegisteredSymbol(mix, a.size, *r));
    // 9 and 3: the first is read.
    mix[12 + 8] = a.codewords[0][12 + 8];
    const auto m = detect::matchRegisteredSymbol(mix, a.size, *r);
    ASSERT_TRUE(m);
    EXPECT_EQ(r->payloads()[m->index], "DAH-pattern");
    EXPECT_EQ(m->runner_up, 3);
}

TEST(DmRegistry, RandomCodewordsNeverMatch) {
    const auto r = registryWith({"DAH-pattern"});
    std::mt19937 rng(5);
    int matched = 0;
    for (int i = 0; i < 3000; ++i) {
        std::vector<std::uint8_t> cw(24);
        for (auto& c : cw)
            c = static_cast<std::uint8_t>(rng());
        if (i % 3 == 0) std::fill(cw.begin() + 10, cw.end(), i % 2 == 0 ? 0x00 : 0xFF); // a blot
        matched += detect::matchRegisteredSymbol(cw, 16, *r) ? 1 : 0;
    }
    EXPECT_EQ(matched, 0);
}

namespace {

// A grey band over the middle of a Data Matrix cell (`quad`: the symbol's corners in the image),
// from `from` to `to` of its height, as an occluder that hides about half its codewords.
void band(cv::Mat& img, const sim::ImageQuad& quad, double from, double to, int grey) {
    const auto& c = quad.corners;
    auto at = [&](double u, double v) {
        const cv::Point2d top = c[0] + (c[1] - c[0]) * u, bottom = c[3] + (c[2] - c[3]) * u;
        return cv::Point(cvRound((top + (bottom - top) * v).x), cvRound((top + (bottom - top) * v).y));
    };
    const std::vector<cv::Point> poly{at(0.1, from), at(0.9, from), at(0.9, to), at(0.1, to)};
    cv::fillConvexPoly(img, poly, cv::Scalar(grey), cv::LINE_AA);
}

} // namespace

TEST(DmRegistry, APatternWhoseSymbolsAnOccluderBrokeReadsByTheRegistry) {
    marker::MarkerRequest req;
    req.payload = "DAH-pattern";
    const marker::Marker m = marker::buildMarker(req).value();
    const auto registry = registryWith({"DAH-pattern"});
    const auto near_miss = registryWith({"DAH-patterm", "DAH-pattern2"});
    int read = 0;
    for (std::uint32_t i = 0; i < 10; ++i) {
        sim::SceneOptions o;
        o.seed = i;
        o.blur_sigma_px = 0.6;
        o.noise_sigma = 2.5;
        o.covered_quads = {"aruco_top_right", "aruco_bottom_left"};
        auto scene = sim::renderScene(m, sim::CameraModel{}, sim::facingPose(200, 15, -10, 36.0 * i), o).value();
        band(scene.image, *scene.quad("dm_top_left"), 0.3, 0.62, 120);
        band(scene.image, *scene.quad("dm_bottom_right"), 0.3, 0.62, 120);

        // The soft re-read (dm_soft.hpp) reads most symbols damaged this way (a third of their
        // codewords as erasures; tests/core/detect/datamatrix/test_dm_soft.cpp): off, so that the
        // registry match is what is tested here.
        detect::DetectorOptions opts;
        opts.read_dm_soft = false;
        EXPECT_TRUE(detect::detect(scene.image, opts).patterns.empty()) << "unreadable without a registry";
        opts.registry = near_miss;
        EXPECT_TRUE(detect::detect(scene.image, opts).patterns.empty()) << "only payloads one character off";
        opts.registry = registry;
        opts.read_dm_by_registry = false;
        EXPECT_TRUE(detect::detect(scene.image, opts).patterns.empty()) << "the path switched off";
        opts.read_dm_by_registry = true;
        const auto r = detect::detect(scene.image, opts);
        ASSERT_LE(r.patterns.size(), 1U);
        if (r.patterns.empty()) continue;
        ++read;
        const auto& p = r.patterns[0];
        EXPECT_EQ(p.payload, "DAH-pattern");
        EXPECT_EQ(p.read_by, detect::ReadBy::RegistrySymbol);
        EXPECT_FALSE(p.aruco_top_right);
        EXPECT_FALSE(p.aruco_bottom_left);
        ASSERT_TRUE(p.dm_top_left || p.dm_bottom_right);
        EXPECT_TRUE(!p.dm_top_left || p.dm_top_left->registry);
        EXPECT_TRUE(!p.dm_bottom_right || p.dm_bottom_right->registry);
    }
    EXPECT_GE(read, 8);
}
