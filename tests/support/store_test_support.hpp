// Shared by the store's tests and fima config's: a temporary folder (temp_dir.hpp), a valid calibration, and
// running a check as an unprivileged user (permissions mean nothing to root, and CI runs as root).
#pragma once

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "server/store/store.hpp"
#include "tests/support/temp_dir.hpp"

namespace fima::server::testing {

using fima::testing::TempDir;

inline nlohmann::json sampleCalibration(double fx = 1000) {
    return {{"format", "fima-calibration/1"},
            {"image_size", {{"width", 1280}, {"height", 720}}},
            {"camera_matrix", {{fx, 0, 640}, {0, fx, 360}, {0, 0, 1}}},
            {"distortion", {-0.1, 0.05, 0, 0, 0}},
            {"rms_px", 0.21}};
}

// A fresh store, fima.db in `dir` (the test fails, and the result is null, when it cannot open).
inline std::unique_ptr<Store> openTestStore(const TempDir& dir) {
    auto store = Store::open(dir.file("fima.db"));
    EXPECT_TRUE(store.ok()) << (store ? "" : store.error().message);
    return store ? std::move(*store) : nullptr;
}

inline void writeFile(const std::string& path, const std::string& bytes) {
    std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

inline std::string readFile(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Runs `check` in a child process and returns what it returned; with `unprivileged`, as user and
// group 65534 (nobody) when this process is root ("cannot drop privileges" if that failed). The
// child writes its answer through a pipe and exits without returning into the test framework (so
// a limit set in it, or a crash, stays there).
inline std::string runInChild(const std::function<std::string()>& check, bool unprivileged = false) {
    int fds[2];
    if (::pipe(fds) != 0) return "pipe failed";
    const pid_t pid = ::fork();
    if (pid == 0) {
        ::close(fds[0]);
        std::string answer;
        if (unprivileged && ::geteuid() == 0 && (::setgid(65534) != 0 || ::setuid(65534) != 0)) {
            answer = "cannot drop privileges";
        } else {
            answer = check();
        }
        const char* p = answer.data();
        std::size_t left = answer.size();
        while (left > 0) {
            const ssize_t n = ::write(fds[1], p, left);
            if (n <= 0) break;
            p += n;
            left -= static_cast<std::size_t>(n);
        }
        ::_exit(0);
    }
    ::close(fds[1]);
    std::string answer;
    char buffer[4096];
    for (;;) {
        const ssize_t n = ::read(fds[0], buffer, sizeof buffer);
        if (n <= 0) break;
        answer.append(buffer, static_cast<std::size_t>(n));
    }
    ::close(fds[0]);
    int status = 0;
    ::waitpid(pid, &status, 0);
    return answer;
}

// runInChild as user and group 65534 (nobody) when this process is root.
inline std::string runUnprivileged(const std::function<std::string()>& check) { return runInChild(check, true); }

} // namespace fima::server::testing
