#include <gtest/gtest.h>

#include <zlib.h>

#include "core/marker/marker_ids.hpp"

using namespace fima::marker;

TEST(MarkerIds, PaperTestVector) {
    auto ids = markerIds("DAH-pattern");
    ASSERT_TRUE(ids.ok());
    EXPECT_EQ(ids->crc, 1166492279u);
    EXPECT_EQ(ids->top_right, 134);
    EXPECT_EQ(ids->bottom_left, 479);
}

TEST(MarkerIds, CrcIsZlibsOverTheUtf8Bytes) {
    const std::string payload = "Stra\xC3\x9F"
                                "e 7 \xE4\xB8\xAD";
    const auto expected = crc32(0L, reinterpret_cast<const Bytef*>(payload.data()), static_cast<uInt>(payload.size()));
    EXPECT_EQ(payloadCrc(payload), expected);
    EXPECT_EQ(payloadCrc("a"), 0xE8B7BE43u); // the well-known CRC-32 of "a"
}

TEST(MarkerIds, IdsStayBelowKAndKMinusOne) {
    for (int k : {2, 3, 100, 2022, 2023, 2319, 2320}) {
        for (const char* p : {"a", "DAH-pattern", "ST-042", "\xE4\xB8\xAD\xE6\x96\x87"}) {
            auto ids = markerIds(p, k);
            ASSERT_TRUE(ids.ok()) << k;
            EXPECT_EQ(static_cast<std::uint32_t>(ids->top_right), ids->crc % static_cast<std::uint32_t>(k));
            EXPECT_EQ(static_cast<std::uint32_t>(ids->bottom_left), ids->crc % static_cast<std::uint32_t>(k - 1));
            EXPECT_LT(ids->top_right, kTag36h10Size);
        }
    }
    // K = 2: the bottom-left id is N mod 1 = 0 for every payload.
    EXPECT_EQ(markerIds("anything", 2)->bottom_left, 0);
}

TEST(MarkerIds, LargestCrcDoesNotOverflow) {
    // N close to 2^32: the modulo must be unsigned.
    std::string p;
    for (int i = 0; i < 1000 && payloadCrc(p) < 0xF0000000u; ++i)
        p = "x" + std::to_string(i);
    ASSERT_GE(payloadCrc(p), 0xF0000000u);
    auto ids = markerIds(p);
    ASSERT_TRUE(ids.ok());
    EXPECT_EQ(ids->top_right, static_cast<int>(payloadCrc(p) % 2023u));
}

TEST(MarkerIds, RejectsKOutOfRange) {
    for (int k : {-1, 0, 1, 2321, 100000}) {
        auto ids = markerIds("x", k);
        ASSERT_FALSE(ids.ok()) << k;
        EXPECT_NE(ids.error().message.find("between 2 and 2320"), std::string::npos);
    }
}

TEST(PayloadValidation, AcceptsUtf8) {
    for (const char* p :
         {"a", "DAH-pattern", "Gr\xC3\xBC\xC3\x9F\x65", "\xE4\xB8\xAD", "\xF0\x9F\x98\x80", "tab\there"}) {
        EXPECT_TRUE(validatePayload(p).ok()) << p;
    }
}

TEST(PayloadValidation, RejectsEmptyNulAndBrokenUtf8) {
    EXPECT_FALSE(validatePayload("").ok());
    EXPECT_FALSE(validatePayload(std::string("a\0b", 3)).ok());
    for (const char* bad : {"\x80", "\xC3", "\xC0\xAF", "\xE0\x80\xAF", "\xED\xA0\x80", "\xF4\x90\x80\x80", "\xFF",
                            "ok\xC3(", "\xF0\x9F\x98"}) {
        auto st = validatePayload(bad);
        EXPECT_FALSE(st.ok()) << bad;
        if (!st.ok()) { EXPECT_NE(st.error().message.find("UTF-8"), std::string::npos); }
    }
}
