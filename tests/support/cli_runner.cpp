#include "tests/support/cli_runner.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace fs = std::filesystem;

namespace fima::test {

std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

std::string quote(const std::string& arg) {
    std::string q = "'";
    for (char c : arg)
        q += c == '\'' ? std::string("'\\''") : std::string(1, c);
    return q + "'";
}

void Cli::SetUp() {
    dir_ = fs::temp_directory_path() / ("fima-cli-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
}

void Cli::TearDown() { fs::remove_all(dir_); }

CliRun Cli::fima(const std::vector<std::string>& args) const {
    std::string cmd = quote(FIMA_BINARY);
    for (const auto& a : args)
        cmd += " " + quote(a);
    cmd += " >" + quote((dir_ / ".out").string()) + " 2>" + quote((dir_ / ".err").string());
    const int status = std::system(cmd.c_str()); // NOLINT(concurrency-mt-unsafe): one test thread
    CliRun r;
    r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(dir_ / ".out");
    r.err = slurp(dir_ / ".err");
    fs::remove(dir_ / ".out");
    fs::remove(dir_ / ".err");
    return r;
}

std::vector<std::string> Cli::files() const {
    std::vector<std::string> names;
    for (const auto& e : fs::recursive_directory_iterator(dir_)) {
        if (!ignored(e.path())) names.push_back(e.path().filename().string());
    }
    std::sort(names.begin(), names.end());
    return names;
}

void Cli::expectRefused(const std::vector<std::string>& args, const std::string& fragment) const {
    const auto before = files();
    const CliRun r = fima(args);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find(fragment), std::string::npos) << "stderr: " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << "stderr: " << r.err;
    EXPECT_EQ(r.err.rfind("fima: error: ", 0), 0u) << r.err;
    EXPECT_EQ(files(), before) << "a refused command left a file behind";
}

} // namespace fima::test
