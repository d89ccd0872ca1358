#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/marker/datamatrix_writer.hpp"
#include "tests/support/peers.hpp"

using namespace fima::marker;

namespace {
// The grid as an image: `scale` px per module, `border` white modules around it.
cv::Mat gridImage(const ModuleGrid& g, int scale = 4, int border = 2) {
    cv::Mat img((g.size() + 2 * border) * scale, (g.size() + 2 * border) * scale, CV_8UC1, cv::Scalar(255));
    for (int r = 0; r < g.size(); ++r) {
        for (int c = 0; c < g.size(); ++c) {
            if (g.black(r, c)) { img(cv::Rect((c + border) * scale, (r + border) * scale, scale, scale)).setTo(0); }
        }
    }
    return img;
}
} // namespace

TEST(DataMatrixWriter, PicksTheSmallestSquareSize) {
    EXPECT_EQ(encodeDataMatrix("%1")->modules.size(), 10);
    EXPECT_EQ(encodeDataMatrix("%DAH-pattern")->modules.size(), 16);
    EXPECT_EQ(encodeDataMatrix("%DAH-pattern")->data_codewords, 12);
    // ZXing's writer would pick a rectangle (8x18) for short text; these must stay square.
    for (const char* t : {"%AB", "%ABCDEFGH", "%0123456789012345"}) {
        auto s = encodeDataMatrix(t);
        ASSERT_TRUE(s.ok());
        const auto& sizes = squareDataMatrixSizes();
        EXPECT_NE(std::find(sizes.begin(), sizes.end(), s->modules.size()), sizes.end());
    }
}

TEST(DataMatrixWriter, HonoursAMinimumSize) {
    auto s = encodeDataMatrix("%A", 18);
    ASSERT_TRUE(s.ok());
    EXPECT_EQ(s->modules.size(), 18);
    EXPECT_EQ(fima::test::zxingDecode(gridImage(s->modules), true), "%A");
    EXPECT_EQ(encodeDataMatrix("%A", 17)->modules.size(), 18); // rounds up to a real size
}

TEST(DataMatrixWriter, FinderAndClockTrackAreWherePrinted) {
    for (const char* t : {"%DAH-pattern", "&x", "%\xE4\xB8\xAD\xE6\x96\x87"}) {
        const ModuleGrid g = encodeDataMatrix(t)->modules;
        const int n = g.size();
        for (int i = 0; i < n; ++i) {
            EXPECT_TRUE(g.black(i, 0)) << "left column is solid";
            EXPECT_TRUE(g.black(n - 1, i)) << "bottom row is solid";
            EXPECT_EQ(g.black(0, i), i % 2 == 0) << "top row alternates from black at the left";
            EXPECT_EQ(g.black(n - 1 - i, n - 1), i % 2 == 0) << "right column alternates from black at the bottom";
        }
    }
}

TEST(DataMatrixWriter, EncodesUtf8BytesThatZxingReadsBack) {
    for (const std::string t :
         {"%Gr\xC3\xBC\xC3\x9F"
          "e",
          "&\xE4\xB8\xAD\xE6\x96\x87\xE6\xA0\x87\xE7\xAD\xBE", "%\xF0\x9F\x98\x80 ok", "%mixed 123 ABC def"}) {
        auto s = encodeDataMatrix(t);
        ASSERT_TRUE(s.ok()) << t;
        EXPECT_EQ(fima::test::zxingDecode(gridImage(s->modules), true), t);
    }
}

TEST(DataMatrixWriter, RefusesWhatNoSquareSymbolHolds) {
    EXPECT_FALSE(encodeDataMatrix("").ok());
    auto huge = encodeDataMatrix(std::string(4000, 'x'));
    ASSERT_FALSE(huge.ok());
    EXPECT_EQ(huge.error().code, fima::Error::Code::CapacityExceeded);
}

TEST(DataMatrixWriter, CodewordTable) {
    EXPECT_EQ(dataMatrixDataCodewords(10), 3);
    EXPECT_EQ(dataMatrixDataCodewords(18), 18);
    EXPECT_EQ(dataMatrixDataCodewords(26), 44);
    EXPECT_EQ(dataMatrixDataCodewords(144), 1558);
    EXPECT_EQ(dataMatrixDataCodewords(11), 0);
}
