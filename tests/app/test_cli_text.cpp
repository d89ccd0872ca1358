// app/cli_text: the command line's tables, cells and times.
#include <gtest/gtest.h>

#include <sstream>

#include "app/cli_text.hpp"

using fima::app::cell;
using fima::app::parseTime;
using fima::app::printTable;

TEST(CliText, TablesAlignByCharactersNotBytes) {
    std::ostringstream out;
    printTable({{"NAME", "IDS"}, {"Süd-7", "134/479"}, {"N", "1/2"}}, "none", out);
    EXPECT_EQ(out.str(), "NAME   IDS\nSüd-7  134/479\nN      1/2\n");
    std::ostringstream empty;
    printTable({{"NAME", "IDS"}}, "no stations", empty);
    EXPECT_EQ(empty.str(), "no stations\n");
}

TEST(CliText, CellsStayOnOneLineAndAreCutAtACharacter) {
    EXPECT_EQ(cell("two\nlines\tand a tab"), "two lines and a tab");
    EXPECT_EQ(cell("éééé", 6), "é...");
    EXPECT_EQ(cell("abc", 3), "abc");
}

TEST(CliText, TimesAsMillisecondsOrIso8601) {
    EXPECT_EQ(*parseTime("1700000000000"), 1700000000000);
    EXPECT_EQ(*parseTime("2024-05-01"), 1714521600000);
    EXPECT_EQ(*parseTime("2024-05-01T10:00"), 1714557600000);
    EXPECT_EQ(*parseTime("2024-05-01 10:00:00Z"), 1714557600000);
    EXPECT_EQ(*parseTime("2024-05-01T12:00:00.250+02:00"), 1714557600250); // 10:00:00.250 UTC
    for (const char* bad : {"yesterday", "2024-13-01", "2024-02-30", "2024-05-01T25:00", "2024-05-01T10:00+2", ""}) {
        auto t = parseTime(bad);
        ASSERT_FALSE(t.ok()) << bad;
        EXPECT_NE(t.error().message.find("ISO 8601"), std::string::npos) << t.error().message;
    }
}
