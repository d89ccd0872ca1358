// Black-box tests of `fima eval`: bad settings refused with exit 2 and nothing written, a tiny
// table1 run that writes its tables and plots, and a tiny docking run resumed.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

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

// --resume reuses the cases an earlier run of the same build finished, and runs again one whose
// saved file does not fit or that another build saved; --resume-any-build reuses that one too.
TEST_F(Cli, EvalDockingResumesFinishedCases) {
    const std::vector<std::string> run{"eval",     "docking", "--trials",  "1",         "--rates", "5",
                                       "--lights", "on,off",  "--out-dir", path("res"), "--quiet"};
    const CliRun first = fima(run);
    ASSERT_EQ(first.exit_code, 0) << first.err;
    const std::string table = slurp(path("res/docking.md"));
    ASSERT_TRUE(std::filesystem::exists(path("res/cases/5hz_light_on.txt")));
    ASSERT_TRUE(std::filesystem::exists(path("res/cases/5hz_light_off.txt")));
    // Spoil one saved case: it is run again (a warning), the other is reused; same table.
    std::ofstream(path("res/cases/5hz_light_off.txt"), std::ios::trunc) << "fima-eval-docking-case v0\n";
    auto resume = run;
    resume.erase(resume.end() - 1); // without --quiet: the reuse is reported
    resume.emplace_back("--resume");
    const CliRun again = fima(resume);
    ASSERT_EQ(again.exit_code, 0) << again.err;
    EXPECT_NE(again.err.find("5 Hz, light on: reused from"), std::string::npos) << again.err;
    EXPECT_EQ(again.err.find("5 Hz, light off: reused"), std::string::npos) << again.err;
    EXPECT_NE(again.err.find("not a saved docking case; running the case again"), std::string::npos) << again.err;
    EXPECT_EQ(slurp(path("res/docking.md")), table);
    // Saved by another build: run again under --resume, reused under --resume-any-build.
    const std::string saved = slurp(path("res/cases/5hz_light_on.txt"));
    const std::size_t crc = saved.find("program-crc32=") + std::string("program-crc32=").size();
    std::string foreign = saved;
    foreign.replace(crc, 8, saved.compare(crc, 8, "00000000") == 0 ? "00000001" : "00000000");
    std::ofstream(path("res/cases/5hz_light_on.txt"), std::ios::trunc) << foreign;
    const CliRun rebuilt = fima(resume);
    ASSERT_EQ(rebuilt.exit_code, 0) << rebuilt.err;
    EXPECT_NE(rebuilt.err.find("saved by another build"), std::string::npos) << rebuilt.err;
    EXPECT_EQ(rebuilt.err.find("5 Hz, light on: reused"), std::string::npos) << rebuilt.err;
    std::ofstream(path("res/cases/5hz_light_on.txt"), std::ios::trunc) << foreign;
    auto any_build = resume;
    any_build.back() = "--resume-any-build";
    const CliRun redrawn = fima(any_build);
    ASSERT_EQ(redrawn.exit_code, 0) << redrawn.err;
    EXPECT_NE(redrawn.err.find("5 Hz, light on: reused from"), std::string::npos) << redrawn.err;
    EXPECT_NE(redrawn.err.find("(saved by another build, 0000000"), std::string::npos) << redrawn.err;
    EXPECT_EQ(slurp(path("res/docking.md")), table);
    // Other settings (another seed): nothing is reused.
    const CliRun other = fima({"eval", "docking", "--trials", "1", "--rates", "5", "--lights", "on", "--seed", "5",
                               "--out-dir", path("res"), "--resume"});
    ASSERT_EQ(other.exit_code, 0) << other.err;
    EXPECT_EQ(other.err.find("reused from"), std::string::npos) << other.err;
}

} // namespace
} // namespace fima::test
