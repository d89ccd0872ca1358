#include <gtest/gtest.h>

#include "core/common/csv.hpp"

using fima::csvField;
using fima::parseCsv;

TEST(Csv, SplitsRowsAndFields) {
    auto rows = parseCsv("payload,file\nST-001,a\r\nST-002,b\n\n");
    ASSERT_TRUE(rows.ok());
    ASSERT_EQ(rows->size(), 3u);
    EXPECT_EQ((*rows)[1].fields, (std::vector<std::string>{"ST-001", "a"}));
    EXPECT_EQ((*rows)[2].line, 3);
}

TEST(Csv, QuotedFieldsHoldCommasQuotesAndNewlines) {
    auto rows = parseCsv("\"a,b\",\"say \"\"hi\"\"\"\n\"two\nlines\",x\nlast");
    ASSERT_TRUE(rows.ok());
    ASSERT_EQ(rows->size(), 3u);
    EXPECT_EQ((*rows)[0].fields, (std::vector<std::string>{"a,b", "say \"hi\""}));
    EXPECT_EQ((*rows)[1].fields[0], "two\nlines");
    EXPECT_EQ((*rows)[2].line, 4);
    EXPECT_EQ((*rows)[2].fields, (std::vector<std::string>{"last"}));
}

TEST(Csv, IgnoresByteOrderMarkAndKeepsEmptyFields) {
    auto rows = parseCsv("\xEF\xBB\xBFx,,y\n");
    ASSERT_TRUE(rows.ok());
    EXPECT_EQ((*rows)[0].fields, (std::vector<std::string>{"x", "", "y"}));
}

TEST(Csv, RejectsBrokenQuoting) {
    EXPECT_FALSE(parseCsv("\"open\n").ok());
    auto r = parseCsv("ok\n\"a\"b\n");
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.error().message.find("line 2"), std::string::npos);
}

TEST(Csv, WrittenFieldsReadBack) {
    EXPECT_EQ(csvField("ST-001"), "ST-001");
    EXPECT_EQ(csvField("a,b"), "\"a,b\"");
    EXPECT_EQ(csvField("say \"hi\""), "\"say \"\"hi\"\"\"");
    const std::vector<std::string> fields{"plain", "a,b", "say \"hi\"", "two\nlines", "cr\rlf", ""};
    std::string line;
    for (const auto& f : fields)
        line += (line.empty() ? "" : ",") + csvField(f);
    auto rows = parseCsv(line + "\n");
    ASSERT_TRUE(rows.ok());
    ASSERT_EQ(rows->size(), 1u);
    EXPECT_EQ((*rows)[0].fields, fields);
}

TEST(Csv, PayloadRowsWithAndWithoutAHeader) {
    auto rows = fima::parsePayloadCsv("Payload,name,FILE\nST-001,Dock A,dock-a\n\"ST,002\",Gate\n");
    ASSERT_TRUE(rows.ok());
    ASSERT_EQ(rows->size(), 2u);
    EXPECT_EQ((*rows)[0].payload, "ST-001");
    EXPECT_EQ((*rows)[0].file, "dock-a");
    EXPECT_EQ((*rows)[0].line, 2);
    EXPECT_EQ((*rows)[1].payload, "ST,002");
    EXPECT_EQ((*rows)[1].file, ""); // the row has no file field
    // Without a header every row is a payload; only the first field counts.
    rows = fima::parsePayloadCsv("ST-001,dock-a\nST-002\n");
    ASSERT_TRUE(rows.ok());
    ASSERT_EQ(rows->size(), 2u);
    EXPECT_EQ((*rows)[0].payload, "ST-001");
    EXPECT_EQ((*rows)[0].file, "");
    EXPECT_TRUE(fima::parsePayloadCsv("payload\n")->empty());
    EXPECT_FALSE(fima::parsePayloadCsv("\"open\n").ok());
}
