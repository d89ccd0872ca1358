// server/service/housekeeping: the service's counters, event retention and store condition, in
// process on a real store file.
#include <gtest/gtest.h>

#include <filesystem>
#include <vector>

#include "server/service/housekeeping.hpp"
#include "tests/support/store_test_support.hpp"

using fima::server::EventLevel;
using fima::server::Housekeeping;
using fima::server::Store;

namespace {

struct HousekeepingRig {
    fima::server::testing::TempDir dir;
    std::unique_ptr<Store> store;
    std::optional<Housekeeping::Counts> counts;
    int fault_changes = 0;
    std::vector<std::string> kept; // the events it asked to keep
    std::unique_ptr<Housekeeping> hk;

    HousekeepingRig() {
        store = fima::server::testing::openTestStore(dir);
        hk = std::make_unique<Housekeeping>(
            *store, "fima.db", Housekeeping::Clock::now(), [this] { return counts; }, [this] { ++fault_changes; },
            [this](EventLevel, const std::string& source, const std::string& message, bool keep) {
                if (keep) kept.push_back(source + ": " + message);
            });
        hk->noteConditionAtStart();
    }
    std::uint64_t counter(const std::string& name) const {
        auto c = store->counters();
        EXPECT_TRUE(c.ok());
        return c && c->contains(name) ? c->at(name) : 0;
    }
    void count(std::uint64_t frames, std::uint64_t reads, std::uint64_t skipped) {
        Housekeeping::Counts c;
        c.stream.emitted = frames;
        c.stream.reads = reads;
        c.skipped_frames = skipped;
        counts = c;
    }
};

} // namespace

TEST(Housekeeping, FlushesTheCountsSinceTheLastFlushAndTheRunOnce) {
    HousekeepingRig rig;
    rig.hk->flushCounters(); // nothing counted yet (no pipeline): nothing written
    EXPECT_EQ(rig.counter("starts"), 0U);
    rig.count(10, 8, 1);
    rig.hk->flushCounters();
    EXPECT_EQ(rig.counter("frames"), 10U);
    EXPECT_EQ(rig.counter("reads"), 8U);
    EXPECT_EQ(rig.counter("skipped_frames"), 1U);
    EXPECT_EQ(rig.counter("starts"), 1U);
    rig.count(25, 20, 1);
    rig.hk->flushCounters();
    EXPECT_EQ(rig.counter("frames"), 25U) << "the delta, not the total again";
    EXPECT_EQ(rig.counter("reads"), 20U);
    EXPECT_EQ(rig.counter("starts"), 1U) << "one run, one start";
    EXPECT_FALSE(rig.hk->storeFault());
    EXPECT_EQ(rig.fault_changes, 0);
}

TEST(Housekeeping, AStoreFileRemovedIsTheFaultLoggedOnce) {
    HousekeepingRig rig;
    rig.count(5, 5, 0);
    std::filesystem::remove(rig.dir.file("fima.db"));
    rig.hk->checkStore();
    EXPECT_TRUE(rig.hk->storeFault());
    EXPECT_EQ(rig.fault_changes, 1);
    ASSERT_EQ(rig.kept.size(), 1U);
    EXPECT_TRUE(rig.kept[0].starts_with("store: fima.db: ")) << rig.kept[0];
    rig.hk->checkStore(); // the same problem: not again
    rig.hk->flushCounters();
    EXPECT_EQ(rig.kept.size(), 1U);
    EXPECT_EQ(rig.fault_changes, 1);
    EXPECT_TRUE(rig.hk->storeFault());
}

TEST(Housekeeping, TheRetentionRunsAtStartThenHourly) {
    HousekeepingRig rig;
    const auto t0 = Housekeeping::Clock::now();
    EXPECT_TRUE(rig.hk->pruneIfDue(t0));
    EXPECT_FALSE(rig.hk->pruneIfDue(t0 + std::chrono::minutes(59)));
    EXPECT_TRUE(rig.hk->pruneIfDue(t0 + std::chrono::minutes(61)));
}
