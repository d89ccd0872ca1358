// core/common/bounded_json.hpp: JSON from outside parsed within its limits, refused at the first
// rule broken, never by recursion.
#include <gtest/gtest.h>

#include <pthread.h>

#include <chrono>
#include <random>
#include <string>

#include "core/common/bounded_json.hpp"
#include "tests/support/strings.hpp"

using fima::checkJsonLimits;
using fima::isJsonLimitError;
using fima::JsonLimits;
using fima::parseBoundedJson;
using nlohmann::json;

namespace {

using fima::testing::contains;

// `depth` arrays inside one another around a 1: "[[[1]]]" for 3.
std::string nestedArrays(std::size_t depth) { return std::string(depth, '[') + "1" + std::string(depth, ']'); }

// `depth` objects inside one another: {"a":{"a":{}}} for 3.
std::string nestedObjects(std::size_t depth) {
    std::string s;
    for (std::size_t i = 1; i < depth; ++i)
        s += "{\"a\":";
    s += "{}";
    s += std::string(depth - 1, '}');
    return s;
}

// Runs `f` on a thread with a stack of `bytes`: a recursion as deep as the input would overflow it.
template <typename F>
void onSmallStack(std::size_t bytes, F f) {
    pthread_attr_t attr;
    ASSERT_EQ(pthread_attr_init(&attr), 0);
    ASSERT_EQ(pthread_attr_setstacksize(&attr, bytes), 0);
    pthread_t thread;
    auto* task = new F(std::move(f));
    const auto run = [](void* p) -> void* {
        auto* t = static_cast<F*>(p);
        (*t)();
        delete t;
        return nullptr;
    };
    ASSERT_EQ(pthread_create(&thread, &attr, run, task), 0);
    ASSERT_EQ(pthread_join(thread, nullptr), 0);
    pthread_attr_destroy(&attr);
}

} // namespace

TEST(BoundedJson, ParsesWhatKeepsTheRules) {
    auto v = parseBoundedJson(R"({"name": "bench", "list": [1, 2.5, true, null, "x\u00e9"], "n": -3})");
    ASSERT_TRUE(v) << v.error().message;
    EXPECT_EQ((*v)["name"], "bench");
    EXPECT_EQ((*v)["list"].size(), 5U);
    EXPECT_EQ((*v)["n"], -3);
    ASSERT_TRUE(parseBoundedJson("7"));
    EXPECT_EQ(*parseBoundedJson("  \"text\"  "), "text");
}

TEST(BoundedJson, Depth64PassesAnd65IsRefusedNamingTheRule) {
    for (const auto& text : {nestedArrays(64), nestedObjects(64)}) {
        auto ok = parseBoundedJson(text);
        ASSERT_TRUE(ok) << ok.error().message;
        EXPECT_TRUE(checkJsonLimits(*ok));
        EXPECT_EQ(*parseBoundedJson(ok->dump()), *ok);
    }
    for (const auto& text : {nestedArrays(65), nestedObjects(65)}) {
        auto refused = parseBoundedJson(text);
        ASSERT_FALSE(refused);
        EXPECT_EQ(refused.error().code, fima::Error::Code::InvalidArgument);
        EXPECT_EQ(refused.error().message, "JSON nested deeper than 64 levels");
        EXPECT_TRUE(isJsonLimitError(refused.error().message));
    }
    JsonLimits three;
    three.max_depth = 3;
    EXPECT_TRUE(parseBoundedJson("[[[]]]", three));
    EXPECT_TRUE(contains(parseBoundedJson("[[[[]]]]", three).error().message, "deeper than 3 levels"));
    EXPECT_TRUE(parseBoundedJson(R"({"a": [1, {"b": 2}], "c": [[3]]})", three));
}

TEST(BoundedJson, AHundredThousandDeepIsRefusedQuicklyWithoutStack) {
    std::string deep_arrays = nestedArrays(100'000);
    std::string deep_objects; // 200 KB of {"a":{"a":... never closed: refused before the end anyway
    for (int i = 0; i < 40'000; ++i)
        deep_objects += "{\"a\":";
    // 256 KiB of stack (sanitizers take room too): a parser that recursed once per level would need megabytes here.
    onSmallStack(std::size_t{256} * 1024, [&] {
        const auto t0 = std::chrono::steady_clock::now();
        for (const std::string* text : {&deep_arrays, &deep_objects}) {
            auto refused = parseBoundedJson(*text);
            EXPECT_FALSE(refused);
            if (!refused) { EXPECT_EQ(refused.error().message, "JSON nested deeper than 64 levels"); }
        }
        const auto took = std::chrono::steady_clock::now() - t0;
        EXPECT_LT(took, std::chrono::milliseconds(500));
    });
}

TEST(BoundedJson, SizeValueAndStringLimits) {
    JsonLimits small;
    small.max_bytes = 16;
    EXPECT_TRUE(parseBoundedJson("[1,2,3]", small));
    auto big = parseBoundedJson("[1,2,3,4,5,6,7,8,9]", small);
    ASSERT_FALSE(big);
    EXPECT_EQ(big.error().message, "JSON larger than 16 bytes");

    JsonLimits few;
    few.max_values = 4; // the array and three numbers
    EXPECT_TRUE(parseBoundedJson("[1,2,3]", few));
    auto many = parseBoundedJson("[1,2,3,4]", few);
    ASSERT_FALSE(many);
    EXPECT_EQ(many.error().message, "JSON holding more than 4 values");
    EXPECT_TRUE(parseBoundedJson(R"({"a":1,"b":2,"c":3})", few));      // keys are not values
    EXPECT_FALSE(parseBoundedJson(R"({"a":[],"b":{},"c":[3]})", few)); // containers are

    JsonLimits short_strings;
    short_strings.max_string_bytes = 4;
    EXPECT_TRUE(parseBoundedJson(R"({"abcd": "wxyz"})", short_strings));
    EXPECT_EQ(parseBoundedJson(R"(["abcde"])", short_strings).error().message, "JSON string longer than 4 bytes");
    EXPECT_EQ(parseBoundedJson(R"({"abcde": 1})", short_strings).error().message, "JSON key longer than 4 bytes");
    // After unescaping: "\u00e9" is two bytes of UTF-8.
    EXPECT_TRUE(parseBoundedJson(R"(["\u00e9\u00e9"])", short_strings));

    // The defaults: 16 MiB, 1 Mi values, 1 MiB strings.
    const JsonLimits d;
    EXPECT_EQ(d.max_depth, 64);
    EXPECT_EQ(d.max_bytes, 16U * 1024 * 1024);
    EXPECT_EQ(d.max_values, 1U << 20);
    EXPECT_EQ(d.max_string_bytes, 1U << 20);
    std::string values = "[";
    for (int i = 0; i < (1 << 20); ++i)
        values += "0,";
    values += "0]";
    EXPECT_EQ(parseBoundedJson(values).error().message, "JSON holding more than 1048576 values");
    EXPECT_EQ(parseBoundedJson("\"" + std::string((1 << 20) + 1, 'x') + "\"").error().message,
              "JSON string longer than 1048576 bytes");
}

TEST(BoundedJson, MalformedJsonSaysWhereWithoutTheLibrarysIds) {
    for (const char* text : {"", "{not json", "[1,2", "[1] 2", "{\"a\" 1}", "tru", "// comment\n1", "1e999"}) {
        auto refused = parseBoundedJson(text);
        ASSERT_FALSE(refused) << text;
        const std::string& m = refused.error().message;
        EXPECT_EQ(m.rfind("malformed JSON", 0), 0U) << m;
        EXPECT_FALSE(contains(m, "json.exception")) << m;
        EXPECT_FALSE(isJsonLimitError(m)) << m;
    }
    EXPECT_TRUE(contains(parseBoundedJson("{not json").error().message, "line 1, column 3")) << "the position";
    EXPECT_FALSE(parseBoundedJson("\"\xff\"")); // not UTF-8
}

TEST(BoundedJson, CheckingAValueInMemoryFollowsTheSameRulesAtAnyDepth) {
    json deep = 1;
    for (int i = 0; i < 100'000; ++i) { // built without recursion, and destroyed without it (nlohmann >= 3.10)
        json outer = json::array();
        outer.push_back(std::move(deep));
        deep = std::move(outer);
    }
    onSmallStack(std::size_t{256} * 1024, [&] {
        auto s = checkJsonLimits(deep);
        ASSERT_FALSE(s);
        EXPECT_EQ(s.error().message, "JSON nested deeper than 64 levels");
    });
    EXPECT_TRUE(checkJsonLimits(*parseBoundedJson(nestedObjects(64))));
    EXPECT_FALSE(checkJsonLimits(*parseBoundedJson(nestedObjects(64)), JsonLimits{63}));
    JsonLimits few;
    few.max_values = 3;
    EXPECT_TRUE(checkJsonLimits(json{{"a", 1}, {"b", 2}}, few));
    EXPECT_EQ(checkJsonLimits(json::array({1, 2, 3}), few).error().message, "JSON holding more than 3 values");
    JsonLimits short_strings;
    short_strings.max_string_bytes = 2;
    EXPECT_FALSE(checkJsonLimits(json{{"abc", 1}}, short_strings));
    EXPECT_FALSE(checkJsonLimits(json::array({"abc"}), short_strings));
}

namespace {

// A random JSON text: a spine of `spine` nested arrays and objects with random siblings (scalars
// and shallow containers); its greatest depth in `max_depth`.
std::string randomValue(std::mt19937& rng, int level, int spine, int& max_depth) {
    std::uniform_int_distribution<int> pick(0, 99);
    if (spine <= 0 && pick(rng) < 85) {
        switch (pick(rng) % 7) {
        case 0:
            return "null";
        case 1:
            return pick(rng) % 2 ? "true" : "false";
        case 2:
            return std::to_string(pick(rng) - 50);
        case 3:
            return std::to_string(pick(rng)) + ".25e" + std::to_string(pick(rng) % 20 - 10);
        case 4:
            return "\"k\\n\\u00e9\\\"" + std::to_string(pick(rng)) + "\"";
        case 5:
            return "18446744073709551615";
        default:
            return "\"\"";
        }
    }
    max_depth = std::max(max_depth, level + 1);
    const bool object = pick(rng) % 2 == 0;
    const int siblings = pick(rng) % 4;
    const int spine_at = siblings == 0 ? 0 : pick(rng) % (siblings + 1);
    std::string s(1, object ? '{' : '[');
    for (int i = 0; i <= siblings; ++i) {
        if (i > 0) s += ',';
        if (object) s += "\"m" + std::to_string(i) + "\":";
        const int child_spine = i == spine_at ? spine - 1 : (pick(rng) < 20 ? 1 : 0);
        s += randomValue(rng, level + 1, child_spine, max_depth);
    }
    s += object ? '}' : ']';
    return s;
}

} // namespace

TEST(BoundedJson, RandomNestedDocumentsParseWithinTheDepthOrAreRefused) {
    std::mt19937 rng(20240519);
    std::uniform_int_distribution<int> spine(0, 130);
    int accepted = 0;
    int refused = 0;
    for (int n = 0; n < 1500; ++n) {
        int depth = 0;
        std::string text = randomValue(rng, 0, spine(rng), depth);
        if (n % 5 == 4) { // damaged: cut short or a byte changed, never a crash
            std::uniform_int_distribution<std::size_t> at(0, text.size() - 1);
            if (n % 2 == 0) {
                text.resize(at(rng));
            } else {
                text[at(rng)] = "[]{},:\"x1"[rng() % 9];
            }
        }
        auto v = parseBoundedJson(text);
        if (v) {
            ++accepted;
            ASSERT_TRUE(checkJsonLimits(*v)) << text;
            ASSERT_EQ(*parseBoundedJson(v->dump()), *v) << text;
            if (n % 5 != 4) { ASSERT_LE(depth, 64) << text; }
        } else {
            ++refused;
            const std::string& m = v.error().message;
            ASSERT_TRUE(m == "JSON nested deeper than 64 levels" || m.rfind("malformed JSON", 0) == 0) << m;
            if (n % 5 != 4) {
                ASSERT_GT(depth, 64) << text;
                ASSERT_EQ(m, "JSON nested deeper than 64 levels");
            }
        }
    }
    EXPECT_GT(accepted, 300);
    EXPECT_GT(refused, 300);
}
