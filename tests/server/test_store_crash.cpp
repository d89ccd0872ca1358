// `kill -9` while settings are being written: every change whose COMMIT returned is in the file,
// each change is whole (setSettings is one transaction), and the file passes integrity_check.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <random>
#include <thread>

#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"

using fima::server::EventLevel;
using fima::server::SettingMap;
using fima::server::Store;
using fima::server::testing::readFile;
using fima::server::testing::TempDir;
using nlohmann::json;

namespace {

// The values iteration `i` writes, all in one transaction.
SettingMap valuesOf(std::int64_t i) {
    json geometry = {{"target", {{"offset_mm", {static_cast<double>(i % 100000), -300, 400}}, {"yaw_deg", 0}}}};
    return {{"log.max_rows", 1000 + i}, {"camera.exposure_us", 10 + i % 90000}, {"docking.geometry", geometry}};
}

// The child: writes in a loop until killed; after each COMMIT returned, appends "i\n" to the side
// file (O_APPEND; the page cache survives the process, so no fsync is needed for kill -9).
[[noreturn]] void writeUntilKilled(const std::string& db_path, const std::string& side_path) {
    auto store = Store::open(db_path);
    if (!store) ::_exit(3);
    const int side = ::open(side_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (side < 0) ::_exit(4);
    for (std::int64_t i = 1; i < 10'000'000; ++i) {
        if (!(*store)->setSettings(valuesOf(i))) ::_exit(5);
        // Events grow the WAL towards its checkpoints, so kills also land inside checkpoints.
        if (!(*store)->appendEvent({0, i, EventLevel::Info, "crash-test", "write " + std::to_string(i), {}})) {
            ::_exit(6);
        }
        const std::string line = std::to_string(i) + "\n";
        if (::write(side, line.data(), line.size()) != static_cast<ssize_t>(line.size())) ::_exit(7);
    }
    ::_exit(0);
}

// The last complete line of the side file (0 when none): the last iteration known committed.
std::int64_t lastCommitted(const std::string& side_path) {
    const std::string text = readFile(side_path);
    const auto end = text.rfind('\n');
    if (end == std::string::npos) return 0;
    const auto start = text.rfind('\n', end - 1);
    const std::size_t first = start == std::string::npos ? 0 : start + 1;
    return std::stoll(text.substr(first, end - first));
}

} // namespace

TEST(StoreCrash, CommittedSettingsSurviveKill9DuringWrites) {
    std::mt19937 rng(20240611);
    std::uniform_int_distribution<int> delay_ms(0, 150);
    for (int run = 0; run < 6; ++run) {
        TempDir dir;
        const auto db_path = dir.file("fima.db");
        const auto side_path = dir.file("committed.txt");
        { ASSERT_TRUE(Store::open(db_path)); } // created; the child then only writes settings

        const pid_t pid = ::fork();
        ASSERT_GE(pid, 0);
        if (pid == 0) writeUntilKilled(db_path, side_path);

        // Wait until the child has committed something, then kill it at a random moment.
        const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
        while (lastCommitted(side_path) < 3 && std::chrono::steady_clock::now() < deadline)
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
        std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms(rng)));
        ASSERT_EQ(::kill(pid, SIGKILL), 0);
        int status = 0;
        ASSERT_EQ(::waitpid(pid, &status, 0), pid);
        ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "the child stopped by itself: " << status;

        const std::int64_t committed = lastCommitted(side_path);
        ASSERT_GE(committed, 3) << "run " << run;
        auto store = Store::open(db_path);
        ASSERT_TRUE(store) << store.error().message;
        EXPECT_TRUE((*store)->integrityCheck()) << "run " << run;
        auto settings = (*store)->settings();
        ASSERT_TRUE(settings);
        // The file holds the last recorded iteration, or the one after it (committed, then killed
        // before its line was written), and all three values of that one iteration.
        const std::int64_t in_file = (*settings)["log.max_rows"].get<std::int64_t>() - 1000;
        EXPECT_TRUE(in_file == committed || in_file == committed + 1)
            << "run " << run << ": side file says " << committed << ", the store holds " << in_file;
        const auto expected = valuesOf(in_file);
        for (const auto& [key, value] : expected) {
            auto normalised = fima::server::validateSetting(key, value);
            ASSERT_TRUE(normalised);
            EXPECT_EQ((*settings)[key], *normalised) << "run " << run << " " << key << " torn at " << in_file;
        }
        // Writing goes on after recovery.
        EXPECT_TRUE((*store)->setSettings(valuesOf(in_file + 1)));
        std::printf("run %d: killed after %lld committed writes; store holds write %lld\n", run,
                    static_cast<long long>(committed), static_cast<long long>(in_file));
    }
}
