// server/service/registry_watcher: the store's registry handed to the detector in process, with a
// real store file: loaded, reloaded after a change (and only then), the collisions said, off when
// the setting says so.
#include <gtest/gtest.h>

#include <vector>

#include "server/service/registry_watcher.hpp"
#include "tests/support/id_collisions.hpp"
#include "tests/support/store_test_support.hpp"

using fima::server::EventLevel;
using fima::server::RegistryWatcher;
using fima::server::Store;

namespace {

struct WatcherRig {
    fima::server::testing::TempDir dir;
    std::unique_ptr<Store> store;
    std::vector<std::shared_ptr<const fima::detect::MarkerRegistry>> published;
    std::vector<std::pair<EventLevel, std::string>> logged;

    WatcherRig() { store = fima::server::testing::openTestStore(dir); }
    RegistryWatcher watcher(bool identify_by_ids) {
        return RegistryWatcher(
            *store, identify_by_ids, fima::marker::kDefaultIdCount,
            [this](std::shared_ptr<const fima::detect::MarkerRegistry> r) { published.push_back(std::move(r)); },
            [this](EventLevel level, const std::string& source, const std::string& message) {
                EXPECT_EQ(source, "registry");
                logged.emplace_back(level, message);
            });
    }
    void add(const std::string& payload) { ASSERT_TRUE(store->addMarker({payload, "station " + payload, ""}).ok()); }
};

} // namespace

TEST(RegistryWatcher, LoadsReloadsOnAChangeOnlyAndSaysTheCollisions) {
    WatcherRig rig;
    rig.add("ST-A");
    rig.add("ST-B");
    RegistryWatcher w = rig.watcher(true);
    EXPECT_TRUE(w.poll()) << "the first poll loads";
    ASSERT_EQ(rig.published.size(), 1U);
    ASSERT_NE(rig.published[0], nullptr);
    EXPECT_EQ(rig.published[0]->size(), 2U);
    EXPECT_EQ(w.current(), rig.published[0]);
    ASSERT_EQ(rig.logged.size(), 1U);
    EXPECT_EQ(rig.logged[0].first, EventLevel::Info);
    EXPECT_EQ(rig.logged[0].second, "ids+registry read with 2 registered payloads");
    w.waitForWarmUp();

    EXPECT_FALSE(w.poll()) << "nothing changed";
    EXPECT_EQ(rig.published.size(), 1U);

    // Two stations with one id pair: both are read by Data Matrix only, and the log says so.
    const auto collision = fima::test::findIdCollision("ST-");
    ASSERT_TRUE(collision);
    rig.add(collision->first);
    rig.add(collision->second);
    EXPECT_TRUE(w.poll());
    ASSERT_EQ(rig.published.size(), 2U);
    EXPECT_EQ(rig.published[1]->size(), 4U);
    EXPECT_EQ(rig.logged.back().first, EventLevel::Warning);
    EXPECT_NE(rig.logged.back().second.find("2 of them share an id pair"), std::string::npos)
        << rig.logged.back().second;
}

TEST(RegistryWatcher, OffPublishesNoRegistry) {
    WatcherRig rig;
    rig.add("ST-A");
    RegistryWatcher w = rig.watcher(false);
    w.load();
    ASSERT_EQ(rig.published.size(), 1U);
    EXPECT_EQ(rig.published[0], nullptr);
    EXPECT_EQ(w.current(), nullptr);
    EXPECT_TRUE(rig.logged.empty());
}

// Another process's change (`fima config markers add` while `fima serve` runs): a second
// connection to the same file, as that process has. Its markers are picked up at the next poll;
// its settings and events are not a registry change.
TEST(RegistryWatcher, AChangeMadeByAnotherProcessIsPickedUp) {
    WatcherRig rig;
    rig.add("ST-A");
    RegistryWatcher w = rig.watcher(true);
    ASSERT_TRUE(w.poll());
    ASSERT_EQ(rig.published.back()->size(), 1U);
    auto other = Store::open(rig.dir.file("fima.db"));
    ASSERT_TRUE(other.ok()) << other.error().message;

    ASSERT_TRUE((*other)->setSetting("camera.fps", 30).ok());
    fima::server::LogEvent e;
    e.time_ms = 1;
    e.level = EventLevel::Info;
    e.source = "config";
    e.message = "a setting changed (fima config)";
    ASSERT_TRUE((*other)->appendEvent(e).ok());
    EXPECT_FALSE(w.poll()) << "no marker changed";
    EXPECT_EQ(rig.published.size(), 1U);

    ASSERT_TRUE((*other)->addMarker({"ST-B", "station B", ""}).ok());
    EXPECT_TRUE(w.poll()) << "a marker added by another process";
    ASSERT_EQ(rig.published.size(), 2U);
    EXPECT_EQ(rig.published.back()->size(), 2U);
    EXPECT_FALSE(w.poll()) << "once";

    ASSERT_TRUE((*other)->deleteMarker("ST-A").ok());
    EXPECT_TRUE(w.poll());
    ASSERT_EQ(rig.published.back()->size(), 1U);
    EXPECT_EQ(rig.published.back()->payloads()[0], "ST-B");
    w.waitForWarmUp();
}

TEST(RegistryWatcher, WithTheReadOffAnotherProcessesMarkersPublishNothingNew) {
    WatcherRig rig;
    RegistryWatcher w = rig.watcher(false);
    ASSERT_TRUE(w.poll());
    auto other = Store::open(rig.dir.file("fima.db"));
    ASSERT_TRUE(other.ok()) << other.error().message;
    ASSERT_TRUE((*other)->addMarker({"ST-C", "station C", ""}).ok());
    EXPECT_FALSE(w.poll());
    EXPECT_EQ(rig.published.size(), 1U);
    EXPECT_EQ(rig.published[0], nullptr);
}
