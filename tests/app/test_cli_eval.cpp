// Black-box tests of `fima eval`: bad settings refused with exit 2 and nothing written, a tiny
// table1 run that writes its tables and plots, and a tiny docking run.
#include <gtest/gtest.h>

#include <filesystem>

#include "tests/support/cli_runner.hpp"

namespace fima::test {
namespace {

TEST_F(Cli, EvalRefusesBadSettings) {
    expectRefused({"eval", "table1", "--views", "0", "--no-save"}, "--views");
    expectRefused({"eval", "table1", "--min-distance", "300", "--max-distance", "250", "--no-save"}, "distances");
    expectRefused({"eval", "table1", "--size", "5mm", "--no-save"}, "marker size");
    expectRefused({"eval", "docking", "--trials", "0"}, "--trials");
    expectRefused({"eval", "docking", "--lights", "dim", "--trials", "1", "--out-dir", path("r")}, "--lights");
    expectRefused({"eval", "docking", "--jobs", "-1", "--trials", "1", "--out-dir", path("r")}, "--jobs");
    expectRefused({"eval", "docking", "--jobs", "300", "--trials", "1", "--out-dir", path("r")}, "--jobs");
    expectRefused({"eval"}, "");
}

TEST_F(Cli, EvalTable1WritesTablesAndPlots) {
    const CliRun r = fima({"eval", "table1", "--views", "1", "--occluded", "0", "--max-distance", "120", "--dataset",
                           path("ds"), "--out-dir", path("res"), "--quiet"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("| DAH, paper's rule (DM + ArUco) |"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("goal (DAH >= 99.5% clean"), std::string::npos);
    for (const char* f : {"table1.md", "table1.csv", "samples.csv", "rate_vs_distance.svg", "rate_vs_angle.svg"})
        EXPECT_TRUE(std::filesystem::exists(path("res/") + f)) << f;
    EXPECT_TRUE(std::filesystem::exists(path("ds/dataset.json")));
    EXPECT_TRUE(r.err.empty()) << r.err; // --quiet: no progress bar
    // The same settings again: the dataset is reused; other settings: refused, the dataset kept.
    const CliRun again = fima({"eval", "table1", "--views", "1", "--occluded", "0", "--max-distance", "120",
                               "--dataset", path("ds"), "--out-dir", path("res"), "--quiet"});
    ASSERT_EQ(again.exit_code, 0) << again.err;
    EXPECT_NE(again.out.find("reused from"), std::string::npos);
    const CliRun other = fima({"eval", "table1", "--views", "1", "--occluded", "0", "--seed", "5", "--dataset",
                               path("ds"), "--out-dir", path("res"), "--quiet"});
    EXPECT_EQ(other.exit_code, 2);
    EXPECT_NE(other.err.find("other settings"), std::string::npos) << other.err;
}

} // namespace
} // namespace fima::test
