// core/detect/datamatrix/dm_decoder: a sampled grid handed to ZXing-cpp.
#include <gtest/gtest.h>

#include <string>

#include "core/detect/datamatrix/dm_decoder.hpp"

using namespace fima;

// ZXing 1.4 throws std::out_of_range (from Deflate in its Data Matrix detector) on this 18x18
// grid, sampled from a far, noisy frame by the guided search. It must read as no symbol, not
// escape from detect().
TEST(DetectorStages, AGridZxingThrowsOnIsNoSymbol) {
    const std::string bits = "101010100010101000101000100000110001100001100110110010110110100010101001100010010110"
                             "101100101000111000011111100010000010111100111000100110010011100100011000001000100001"
                             "001001011101111011101010111110100011010001110001100011011110010100111111111111010001"
                             "111010011111000110110011101100001111111110011001101000111111111111111111";
    ASSERT_EQ(bits.size(), 18U * 18U);
    detect::SampledSymbol symbol;
    symbol.size = 18;
    for (const char b : bits)
        symbol.modules.push_back(b == '1' ? 1 : 0);
    detect::DecodeScratch scratch;
    std::string text = "unset";
    EXPECT_NO_THROW(text = detect::decodeModules(symbol, scratch));
    EXPECT_EQ(text, "");
}
