// ECC200 codewords and Reed-Solomon with erasures (core/detect/datamatrix/dm_codewords.hpp), and the joint
// reading of a pattern's two Data Matrix symbols (core/detect/datamatrix/dm_joint.hpp) with its false-read
// analysis: damaged pairs that neither symbol reads alone are read together, and no damaged,
// mismatched or random pair ever gives a wrong payload.
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <random>

#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/detect/datamatrix/dm_decoder.hpp"
#include "core/detect/datamatrix/dm_joint.hpp"
#include "core/marker/datamatrix_writer.hpp"

using namespace fima;
using detect::SampledSymbol;

namespace {

SampledSymbol symbolOf(const std::string& text, int min_size = 0) {
    const auto s = marker::encodeDataMatrix(text, min_size).value();
    SampledSymbol out;
    out.size = s.modules.size();
    for (int r = 0; r < out.size; ++r)
        for (int c = 0; c < out.size; ++c)
            out.modules.push_back(s.modules.black(r, c) ? 1 : 0);
    return out;
}

// The two symbols of a DAH pattern: "%" and "&" + payload at one size.
std::pair<SampledSymbol, SampledSymbol> pairOf(const std::string& payload) {
    const auto a = symbolOf("%" + payload), b = symbolOf("&" + payload);
    const int n = std::max(a.size, b.size);
    return {symbolOf("%" + payload, n), symbolOf("&" + payload, n)};
}

// Flips the modules of a disc (an occluder of random grey: some modules read wrong) inside the
// data region; returns how many changed.
int smudge(SampledSymbol& s, double cr, double cc, double radius, std::mt19937& rng) {
    int changed = 0;
    for (int r = 1; r < s.size - 1; ++r) {
        for (int c = 1; c < s.size - 1; ++c) {
            if ((r - cr) * (r - cr) + (c - cc) * (c - cc) > radius * radius) continue;
            auto& m = s.modules[static_cast<std::size_t>(r * s.size + c)];
            const std::uint8_t v = rng() % 2;
            changed += v != m ? 1 : 0;
            m = v;
        }
    }
    return changed;
}

} // namespace

TEST(DmCodewords, ReadAndWriteRoundTripEverySingleAndMultiRegionSize) {
    int sizes_checked = 0;
    for (const int n : marker::squareDataMatrixSizes()) {
        if (n > 64) break;
        const auto layout = detect::dmSquareLayout(n).value();
        const std::string text = "%" + std::string(static_cast<std::size_t>(layout.data_codewords / 2), 'A');
        const SampledSymbol s = symbolOf(text, n);
        ASSERT_EQ(s.size, n);
        std::vector<std::uint8_t> cw, back;
        ASSERT_TRUE(detect::readDmCodewords(s.modules, n, cw));
        ASSERT_EQ(cw.size(), static_cast<std::size_t>(layout.data_codewords + layout.error_codewords)) << n;
        ASSERT_TRUE(detect::writeDmCodewords(cw, n, back));
        EXPECT_EQ(back, s.modules) << "size " << n; // finder patterns and the fixed corner included
        if (layout.blocks == 1) {
            // What libdmtx wrote is a Reed-Solomon codeword with no error: our codec agrees.
            auto copy = cw;
            const auto c = detect::correctDmCodewords(copy, layout, {}, 0);
            ASSERT_TRUE(c.has_value()) << n;
            EXPECT_EQ(c->errors, 0) << n;
            EXPECT_EQ(copy, cw);
        }
        ++sizes_checked;
    }
    EXPECT_GE(sizes_checked, 15);
    std::vector<std::uint8_t> out;
    EXPECT_FALSE(detect::readDmCodewords(std::vector<std::uint8_t>(121, 0), 11, out)); // no such size
    EXPECT_FALSE(detect::readDmCodewords(std::vector<std::uint8_t>(99, 0), 10, out));  // not 10 x 10
    EXPECT_FALSE(detect::writeDmCodewords(std::vector<std::uint8_t>(3, 0), 10, out));  // 8 codewords wanted
    EXPECT_FALSE(detect::dmSquareLayout(13).has_value());
}

TEST(DmCodewords, ErasuresDoubleTheCorrectionPower) {
    const SampledSymbol s = symbolOf("%ST-042/DOCK", 18);
    const auto layout = detect::dmSquareLayout(18).value();
    std::vector<std::uint8_t> cw;
    ASSERT_TRUE(detect::readDmCodewords(s.modules, 18, cw));
    const int nroots = layout.error_codewords; // 14
    std::mt19937 rng(3);
    for (int trial = 0; trial < 50; ++trial) {
        std::vector<int> positions(cw.size());
        std::iota(positions.begin(), positions.end(), 0);
        std::shuffle(positions.begin(), positions.end(), rng);
        // nroots erasures, no spare: corrected.
        auto damaged = cw;
        std::vector<int> erasures(positions.begin(), positions.begin() + nroots);
        for (const int p : erasures)
            damaged[static_cast<std::size_t>(p)] ^= static_cast<std::uint8_t>(1 + rng() % 255);
        auto fixed = damaged;
        const auto c = detect::correctDmCodewords(fixed, layout, erasures, 0);
        ASSERT_TRUE(c.has_value());
        EXPECT_EQ(fixed, cw);
        // The same damage with two spare: refused (14 > 14 - 2).
        auto refused = damaged;
        EXPECT_FALSE(detect::correctDmCodewords(refused, layout, erasures, 2).has_value());
        // nroots / 2 errors, nothing said: corrected, counted as errors.
        auto errs = cw;
        for (int k = 0; k < nroots / 2; ++k)
            errs[static_cast<std::size_t>(positions[static_cast<std::size_t>(k)])] ^= 0x5A;
        const auto e = detect::correctDmCodewords(errs, layout, {}, 0);
        ASSERT_TRUE(e.has_value());
        EXPECT_EQ(e->errors, nroots / 2);
        EXPECT_EQ(errs, cw);
    }
    std::vector<int> bad{-1};
    auto copy = cw;
    EXPECT_FALSE(detect::correctDmCodewords(copy, layout, bad, 0).has_value());
}

TEST(DmJoint, PairsThatNeitherSymbolReadsAloneAreReadTogether) {
    const std::string payload = "ST-042/DOCK";
    std::mt19937 rng(11);
    int both_failed = 0, joint_read = 0, wrong = 0;
    detect::DecodeScratch ws;
    for (int trial = 0; trial < 300; ++trial) {
        auto [a, b] = pairOf(payload);
        const int n = a.size;
        std::uniform_real_distribution<double> at(1.0, n - 2.0);
        // Two or three smudges on each symbol, at different places.
        for (int k = 0; k < 2 + trial % 2; ++k) {
            smudge(a, at(rng), at(rng), 2.0 + (rng() % 10) / 10.0, rng);
            smudge(b, at(rng), at(rng), 2.0 + (rng() % 10) / 10.0, rng);
        }
        if (!detect::decodeModules(a, ws).empty() || !detect::decodeModules(b, ws).empty()) continue;
        ++both_failed;
        const auto r = detect::readDataMatrixPair(a, b, ws);
        if (!r) continue;
        if (r->payload != payload) {
            ++wrong;
            continue;
        }
        ++joint_read;
    }
    EXPECT_EQ(wrong, 0);
    ASSERT_GE(both_failed, 50);
    // The joint read recovers a real share of the pairs neither symbol reads alone.
    EXPECT_GE(joint_read, both_failed / 10) << joint_read << " of " << both_failed;
    std::printf("joint read: %d of %d pairs that neither symbol read alone\n", joint_read, both_failed);
}

TEST(DmJoint, NoWrongPayloadFromMismatchedRandomOrSameSpotDamage) {
    std::mt19937 rng(5);
    detect::DecodeScratch ws;
    int reads = 0;
    for (int trial = 0; trial < 300; ++trial) {
        // Two different payloads' symbols at one size, each damaged: never one payload.
        auto [a, unused_b] = pairOf("ST-042/DOCK");
        auto [unused_a, b] = pairOf("ST-043/DOCK");
        static_cast<void>(unused_a);
        static_cast<void>(unused_b);
        const int n = a.size;
        ASSERT_EQ(b.size, n);
        std::uniform_real_distribution<double> at(1.0, n - 2.0);
        smudge(a, at(rng), at(rng), 2.5, rng);
        smudge(b, at(rng), at(rng), 2.5, rng);
        if (auto r = detect::readDataMatrixPair(a, b, ws)) {
            // Only where one symbol reads alone may it give its own payload, and the check on the
            // other symbol must then fail: so nothing at all.
            ADD_FAILURE() << "read '" << r->payload << "' from two different payloads";
            ++reads;
        }
        // Random modules: nothing.
        SampledSymbol ra, rb;
        ra.size = rb.size = n;
        for (int i = 0; i < n * n; ++i) {
            ra.modules.push_back(rng() % 2);
            rb.modules.push_back(rng() % 2);
        }
        EXPECT_FALSE(detect::readDataMatrixPair(ra, rb, ws).has_value());
    }
    EXPECT_EQ(reads, 0);
    // Sizes that differ: nothing.
    const auto small = symbolOf("%A"), big = symbolOf("&A", 20);
    EXPECT_FALSE(detect::readDataMatrixPair(small, big, ws).has_value());
}
