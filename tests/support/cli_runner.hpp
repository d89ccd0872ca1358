// Runs the fima binary (FIMA_BINARY) the way a user does, for the black-box CLI tests: a fresh
// temporary folder per test, the command's exit code, stdout and stderr, and the check that bad
// input is refused (exit code 2, one line on stderr, no file written).
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

namespace fima::test {

struct CliRun {
    int exit_code = -1;
    std::string out;
    std::string err;
};

// The whole file, or "" when it cannot be read.
std::string slurp(const std::filesystem::path& p);

// Single-quotes an argument for /bin/sh.
std::string quote(const std::string& arg);

class Cli : public ::testing::Test {
  protected:
    void SetUp() override;
    void TearDown() override;

    // Runs `fima args...` through /bin/sh, stdout and stderr captured in files of dir_.
    CliRun fima(const std::vector<std::string>& args) const;
    std::string path(const std::string& name) const { return (dir_ / name).string(); }
    // Every file and folder name below dir_ but the ignored ones, sorted.
    std::vector<std::string> files() const;
    // Files that files() leaves out (none here).
    virtual bool ignored(const std::filesystem::path& /*file*/) const { return false; }
    // Bad input: exit code 2, one line on stderr holding `fragment`, and no file written.
    void expectRefused(const std::vector<std::string>& args, const std::string& fragment) const;

    std::filesystem::path dir_;
};

} // namespace fima::test
