// server/fleet/fleet_registry: the fleet's registry document parsed within its limits (each refusal
// in words naming the entry), applied to a real store file in one transaction (adds, removes,
// changes; a document delivered again writes nothing; a bad one changes nothing and is logged
// once), its version kept across a reopen, and the detector's registry following it through the
// RegistryWatcher.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/marker/marker_ids.hpp"
#include "server/fleet/fleet_registry.hpp"
#include "server/service/registry_watcher.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"

using fima::fleet::FleetRegistrySync;
using fima::fleet::kFleetRegistryMaxBytes;
using fima::fleet::parseFleetRegistry;
using fima::server::EventLevel;
using fima::server::MarkerEntry;
using fima::server::RegistryWatcher;
using fima::server::Store;
using fima::server::testing::TempDir;
using nlohmann::json;

namespace {

using fima::testing::contains;

json station(const std::string& payload, const std::string& name = "", const std::string& note = "") {
    return {{"payload", payload}, {"name", name}, {"note", note}};
}

std::string document(const std::string& version, const json& markers) {
    return json{{"format", "fima-fleet-registry/1"}, {"version", version}, {"markers", markers}}.dump();
}

// The error parseFleetRegistry gives `text` ("" when it accepts it).
std::string refusal(const std::string& text) {
    auto parsed = parseFleetRegistry(text);
    return parsed ? std::string() : parsed.error().message;
}

std::vector<std::string> payloads(const Store& store) {
    std::vector<std::string> out;
    auto list = store.markers();
    if (!list) return {"(the store cannot be read: " + list.error().message + ")"};
    for (const auto& m : *list)
        out.push_back(m.payload);
    return out;
}

struct Rig {
    TempDir dir;
    std::unique_ptr<Store> store = fima::server::testing::openTestStore(dir);
    std::vector<std::pair<EventLevel, std::string>> logged;

    Rig() { EXPECT_TRUE(store->setSetting("fleet.registry_topic", "fima/fleet/registry").ok()); }
    FleetRegistrySync sync() {
        return FleetRegistrySync(*store, "mqtt topic fima/fleet/registry",
                                 [this](EventLevel level, const std::string& source, const std::string& message) {
                                     EXPECT_EQ(source, "fleet");
                                     logged.emplace_back(level, message);
                                 });
    }
    [[nodiscard]] int warnings() const {
        int n = 0;
        for (const auto& [level, message] : logged)
            n += level == EventLevel::Warning ? 1 : 0;
        return n;
    }
};

} // namespace

// ---- the document ----

TEST(FleetRegistryDocument, AGoodDocumentGivesItsVersionAndStationsInOrder) {
    auto doc = parseFleetRegistry(document(
        "2024-05-01.2", json::array({station("ST-2", "Bay 2", "left\nof the door"), station("ST-1", "Bay 1")})));
    ASSERT_TRUE(doc) << doc.error().message;
    EXPECT_EQ(doc->version, "2024-05-01.2");
    ASSERT_EQ(doc->markers.size(), 2U);
    EXPECT_EQ(doc->markers[0].payload, "ST-2");
    EXPECT_EQ(doc->markers[0].name, "Bay 2");
    EXPECT_EQ(doc->markers[0].note, "left\nof the door");
    EXPECT_EQ(doc->markers[1].payload, "ST-1");
    EXPECT_EQ(doc->markers[1].note, "");
    // Its JSON is a document again, the same.
    auto again = parseFleetRegistry(fima::fleet::fleetRegistryJson(*doc).dump());
    ASSERT_TRUE(again);
    EXPECT_EQ(again->version, doc->version);
    EXPECT_EQ(again->markers.size(), 2U);
    EXPECT_TRUE(parseFleetRegistry(document("empty list", json::array()))) << "a plant may clear its list";
}

// A reader's own export is a document once it has a version: a configuration backup, or the list
// GET /api/markers answers (their other fields ignored).
TEST(FleetRegistryDocument, ABackupOrAMarkersListWithAVersionIsADocument) {
    const json backup = {{"format", "fima-config/1"},
                         {"schema_version", 6},
                         {"version", "from reader 7"},
                         {"settings", {{"camera.fps", 30}, {"docking.geometry", {{"camera", {{"x_mm", 1}}}}}}},
                         {"calibrations", json::array()},
                         {"markers", {{{"payload", "ST-1"}, {"name", "one"}, {"note", ""}, {"created_ms", 12}}}}};
    auto doc = parseFleetRegistry(backup.dump());
    ASSERT_TRUE(doc) << doc.error().message;
    EXPECT_EQ(doc->markers.size(), 1U);
    const json list = {{"version", "v3"},
                       {"markers",
                        {{{"payload", "ST-1"},
                          {"name", "one"},
                          {"note", ""},
                          {"created_ms", 1},
                          {"updated_ms", 2},
                          {"ids", {134, 479}}}}},
                       {"id_count", 2023},
                       {"collisions", json::array()},
                       {"size_mm", 50}};
    EXPECT_TRUE(parseFleetRegistry(list.dump()));
}

TEST(FleetRegistryDocument, EachRefusalSaysWhatIsWrongInWords) {
    // Too big: refused by its size before it is parsed.
    const std::string big(kFleetRegistryMaxBytes + 1, ' ');
    EXPECT_EQ(refusal(big), "the document is 1025 KiB, more than the 1024 KiB a fleet registry may be");
    // Too deep: the bounded parser stops at the ninth level.
    EXPECT_EQ(refusal(R"({"version": "1", "markers": [], "x": [[[[[[[[1]]]]]]]]})"),
              "JSON nested deeper than 8 levels");
    EXPECT_EQ(refusal(std::string(100000, '[')), "JSON nested deeper than 8 levels");
    // Too many stations.
    json many = json::array();
    for (int i = 0; i <= 10000; ++i)
        many.push_back({{"payload", "S" + std::to_string(i)}});
    EXPECT_EQ(refusal(document("v", many)), "markers: 10001 stations, more than the 10000 a fleet registry may hold");
    many.erase(many.begin());
    EXPECT_EQ(refusal(document("v", many)), "") << "10 000 is the limit, allowed";
    // Not JSON, not an object, another format.
    EXPECT_TRUE(refusal("{\"version\": ").starts_with("malformed JSON: ")) << refusal("{\"version\": ");
    EXPECT_EQ(refusal("[1, 2]"), "the document must be a JSON object with \"version\" and \"markers\"");
    EXPECT_EQ(refusal(R"({"format": "fima-calibration/1", "version": "1", "markers": []})"),
              "format: \"fima-calibration/1\" is not a fleet registry (fima-fleet-registry/1, or a fima-config/1 "
              "backup with a \"version\")");
    // The version.
    EXPECT_EQ(refusal(R"({"markers": []})"),
              "\"version\" is missing: the plant's name for this list, e.g. \"2024-05-01.1\"");
    EXPECT_EQ(refusal(R"({"version": 7, "markers": []})"), "version: expected a string");
    EXPECT_EQ(refusal(R"({"version": "", "markers": []})"), "version: empty");
    EXPECT_EQ(refusal(document(std::string(65, 'v'), json::array())), "version: longer than 64 bytes");
    EXPECT_EQ(refusal(document("a\u0007b", json::array())), "version: holds a control character");
    // The markers.
    EXPECT_EQ(refusal(R"({"version": "1"})"), "\"markers\" is missing: the stations, an array");
    EXPECT_EQ(refusal(R"({"version": "1", "markers": {"payload": "ST-1"}})"), "markers: expected an array of stations");
    EXPECT_EQ(refusal(document("1", json::array({"ST-1"}))),
              "markers[0]: expected an object {\"payload\", \"name\", \"note\"}");
    EXPECT_EQ(refusal(document("1", json::array({station("ST-1"), {{"name", "no payload"}}}))),
              "markers[1]: \"payload\" is missing");
    EXPECT_EQ(refusal(document("1", json::array({{{"payload", 42}}}))), "markers[0].payload: expected a string");
    EXPECT_EQ(refusal(document("1", json::array({{{"payload", "ST-1"}, {"name", 3}}}))),
              "markers[0].name: expected a string");
    EXPECT_EQ(refusal(document("1", json::array({{{"payload", "ST-1"}, {"nmae", "typo"}}}))),
              "markers[0]: unknown field 'nmae' (payload, name, note)");
    // A payload as the store's registry takes it (the marker spec's rules, validatePayload).
    EXPECT_EQ(refusal(document("1", json::array({station("")}))), "markers[0].payload: payload is empty");
    EXPECT_EQ(refusal(document("1", json::array({station(std::string(256, 'p'))}))),
              "markers[0].payload: longer than 255 bytes");
    EXPECT_EQ(refusal(document("1", json::array({station("ST\u0001")}))),
              "markers[0].payload: holds a control character");
    EXPECT_EQ(refusal(document("1", json::array({station("ST-1", std::string(201, 'n'))}))),
              "markers[0].name: longer than 200 bytes (station 'ST-1')");
    EXPECT_EQ(refusal(document("1", json::array({station("ST-1", "one", std::string(2001, 'n'))}))),
              "markers[0].note: longer than 2000 bytes (station 'ST-1')");
    // Duplicates.
    EXPECT_EQ(refusal(document("1", json::array({station("ST-1"), station("ST-2"), station("ST-1", "again")}))),
              "markers[2]: payload 'ST-1' appears twice (also markers[0])");
}

// ---- applied to a store ----

TEST(FleetRegistrySync, AppliesAddsRemovesAndChangesInOneTransaction) {
    Rig rig;
    ASSERT_TRUE(rig.store->addMarker({"OLD-1", "local", ""}).ok());
    ASSERT_TRUE(rig.store->addMarker({"ST-1", "Bay 1", ""}).ok());
    auto sync = rig.sync();
    EXPECT_TRUE(sync.status()["version"].is_null());
    const auto before = rig.store->registryGeneration();
    sync.onDocument(document("v1", json::array({station("ST-1", "Bay one", "moved"), station("ST-2", "Bay 2")})));
    EXPECT_EQ(rig.store->registryGeneration(), before + 1) << "one transaction, one change of the registry";
    EXPECT_EQ(payloads(*rig.store), (std::vector<std::string>{"ST-1", "ST-2"}));
    auto st1 = rig.store->marker("ST-1");
    ASSERT_TRUE(st1 && *st1);
    EXPECT_EQ((*st1)->name, "Bay one");
    EXPECT_EQ((*st1)->note, "moved");
    const json s = sync.status();
    EXPECT_EQ(s["source"], "mqtt topic fima/fleet/registry");
    EXPECT_EQ(s["version"], "v1");
    EXPECT_EQ(s["markers"], 2);
    EXPECT_TRUE(s["applied_at"].get<std::string>().ends_with("Z")) << s.dump();
    EXPECT_TRUE(s["last_error"].is_null());
    EXPECT_EQ(s["documents"]["received"], 1);
    EXPECT_EQ(s["documents"]["applied"], 1);
    ASSERT_EQ(rig.logged.size(), 1U);
    EXPECT_EQ(rig.logged[0].first, EventLevel::Info);
    EXPECT_EQ(rig.logged[0].second, "the fleet's registry version 'v1' from mqtt topic fima/fleet/registry applied: 2 "
                                    "stations (1 added, 1 removed, 1 changed)");
}

// The broker re-sends the retained message after every reconnect: the same document writes
// nothing, whether it is the same bytes or the same content written otherwise.
TEST(FleetRegistrySync, TheSameDocumentAgainWritesNothing) {
    Rig rig;
    auto sync = rig.sync();
    const std::string doc = document("v1", json::array({station("ST-1", "Bay 1"), station("ST-2")}));
    sync.onDocument(doc);
    const auto generation = rig.store->registryGeneration();
    const auto record = *rig.store->fleetRegistryRecord();
    ASSERT_TRUE(record);
    auto events = rig.store->countEvents({});
    for (int i = 0; i < 5; ++i)
        sync.onDocument(doc);
    // The same stations and version, in another order and spelling.
    sync.onDocument(
        json{{"version", "v1"}, {"markers", json::array({{{"payload", "ST-2"}}, station("ST-1", "Bay 1")})}}.dump(2));
    EXPECT_EQ(rig.store->registryGeneration(), generation);
    EXPECT_EQ((*rig.store->fleetRegistryRecord())->applied_ms, record->applied_ms) << "not even the record";
    EXPECT_EQ(*rig.store->countEvents({}), *events);
    EXPECT_EQ(rig.logged.size(), 1U) << "only the first was applied";
    const json s = sync.status();
    EXPECT_EQ(s["documents"]["received"], 7);
    EXPECT_EQ(s["documents"]["applied"], 1);
    EXPECT_EQ(s["documents"]["unchanged"], 6);
    // A new version of the same stations: the record only, the registry as it was.
    sync.onDocument(document("v2", json::array({station("ST-1", "Bay 1"), station("ST-2")})));
    EXPECT_EQ(rig.store->registryGeneration(), generation);
    EXPECT_EQ((*rig.store->fleetRegistryRecord())->version, "v2");
    EXPECT_EQ(sync.status()["version"], "v2");
}

TEST(FleetRegistrySync, ABadDocumentChangesNothingAndIsLoggedOnce) {
    Rig rig;
    auto sync = rig.sync();
    sync.onDocument(document("v1", json::array({station("ST-1")})));
    const auto generation = rig.store->registryGeneration();
    const std::string bad = document("v2", json::array({station("ST-1"), station("ST-1")}));
    for (int i = 0; i < 3; ++i)
        sync.onDocument(bad); // a broker re-sending it after each reconnect
    EXPECT_EQ(rig.store->registryGeneration(), generation);
    EXPECT_EQ(payloads(*rig.store), std::vector<std::string>{"ST-1"});
    EXPECT_EQ((*rig.store->fleetRegistryRecord())->version, "v1");
    EXPECT_EQ(rig.warnings(), 1);
    EXPECT_EQ(rig.logged.back().second, "the fleet's registry from mqtt topic fima/fleet/registry was refused, "
                                        "nothing changed: markers[1]: payload 'ST-1' appears twice (also markers[0])");
    json s = sync.status();
    EXPECT_EQ(s["version"], "v1") << "the version held stays";
    EXPECT_EQ(s["last_error"], "markers[1]: payload 'ST-1' appears twice (also markers[0])");
    EXPECT_FALSE(s["last_error_at"].is_null());
    EXPECT_EQ(s["documents"]["refused"], 3);
    // Another bad document is logged too; an empty one (the retained message cleared) is refused.
    sync.onDocument("{\"version\": \"v3\"}");
    sync.onDocument("");
    sync.onDocument("");
    EXPECT_EQ(rig.warnings(), 3);
    EXPECT_TRUE(contains(sync.status()["last_error"].get<std::string>(), "its retained message was cleared"));
    EXPECT_EQ(payloads(*rig.store), std::vector<std::string>{"ST-1"});
    // A good one clears the error.
    sync.onDocument(document("v4", json::array({station("ST-4")})));
    s = sync.status();
    EXPECT_TRUE(s["last_error"].is_null());
    EXPECT_EQ(s["version"], "v4");
    EXPECT_EQ(payloads(*rig.store), std::vector<std::string>{"ST-4"});
}

// A reader started without its broker still says which version it holds.
TEST(FleetRegistrySync, TheVersionIsKeptAcrossAReopen) {
    Rig rig;
    {
        auto sync = rig.sync();
        sync.onDocument(document("plant-list 12", json::array({station("ST-1"), station("ST-2")})));
    }
    const auto applied_ms = (*rig.store->fleetRegistryRecord())->applied_ms;
    rig.store.reset();
    auto reopened = Store::open(rig.dir.file("fima.db"));
    ASSERT_TRUE(reopened) << reopened.error().message;
    rig.store = std::move(*reopened);
    auto record = rig.store->fleetRegistryRecord();
    ASSERT_TRUE(record && *record);
    EXPECT_EQ((*record)->version, "plant-list 12");
    EXPECT_EQ((*record)->source, "mqtt topic fima/fleet/registry");
    EXPECT_EQ((*record)->markers, 2);
    EXPECT_EQ((*record)->applied_ms, applied_ms);
    auto sync = rig.sync();
    const json s = sync.status();
    EXPECT_EQ(s["version"], "plant-list 12");
    EXPECT_EQ(s["markers"], 2);
    EXPECT_EQ(s["applied_at"], fima::server::utcTime(applied_ms));
    EXPECT_EQ(s["documents"]["received"], 0);
}

// The fleet's list wins: a restore (or `fima config markers`) changes the registry; poll() puts
// the fleet's back. With fleet.registry_topic cleared, the registry is the reader's own again.
TEST(FleetRegistrySync, TheFleetsListWinsOverARestoreAndNotOnceTheTopicIsCleared) {
    Rig rig;
    auto sync = rig.sync();
    EXPECT_FALSE(sync.poll()) << "no document yet";
    sync.onDocument(document("v1", json::array({station("ST-1")})));
    EXPECT_FALSE(sync.poll()) << "nothing moved";
    auto backup = rig.store->exportConfiguration();
    ASSERT_TRUE(backup);
    (*backup)["markers"] = json::array({{{"payload", "LOCAL"}}});
    ASSERT_TRUE(rig.store->importConfiguration(*backup).ok());
    EXPECT_EQ(payloads(*rig.store), std::vector<std::string>{"LOCAL"});
    EXPECT_TRUE(sync.poll());
    EXPECT_EQ(payloads(*rig.store), std::vector<std::string>{"ST-1"});
    EXPECT_EQ(sync.status()["reapplied"], 1);
    EXPECT_FALSE(sync.poll());

    ASSERT_TRUE(rig.store->setSetting("fleet.registry_topic", "").ok());
    ASSERT_TRUE(rig.store->addMarker({"MINE", "", ""}).ok());
    EXPECT_FALSE(sync.poll());
    sync.onDocument(document("v2", json::array({station("ST-2")})));
    EXPECT_EQ(payloads(*rig.store), (std::vector<std::string>{"MINE", "ST-1"}));
    EXPECT_EQ(sync.status()["documents"]["ignored"], 1);
}

// A store that refuses writes (read-only here): the registry is unchanged, the status says so
// without the file's path, and the next delivery tries again.
TEST(FleetRegistrySync, AStoreThatCannotWriteChangesNothingAndSaysSoWithoutItsPath) {
    Rig rig;
    rig.store.reset();
    fima::server::StoreOptions ro;
    ro.read_only = true;
    auto opened = Store::open(rig.dir.file("fima.db"), ro);
    ASSERT_TRUE(opened) << opened.error().message;
    rig.store = std::move(*opened);
    auto sync = rig.sync();
    const std::string doc = document("v1", json::array({station("ST-1")}));
    sync.onDocument(doc);
    sync.onDocument(doc);
    EXPECT_TRUE(payloads(*rig.store).empty());
    const json s = sync.status();
    EXPECT_EQ(s["documents"]["failed"], 2);
    const std::string error = s["last_error"].get<std::string>();
    EXPECT_TRUE(contains(error, "version 'v1' could not be applied")) << error;
    EXPECT_FALSE(contains(error, rig.dir.file("fima.db"))) << error;
    int errors = 0;
    for (const auto& [level, message] : rig.logged)
        errors += level == EventLevel::Error ? 1 : 0;
    EXPECT_EQ(errors, 1) << "the same failure logged once";
}

// The detector takes the fleet's registry without more wiring: the RegistryWatcher sees the
// store's registryGeneration move, and only when the registry changed.
TEST(FleetRegistrySync, TheDetectorsRegistryFollowsThroughTheRegistryWatcher) {
    Rig rig;
    std::vector<std::shared_ptr<const fima::detect::MarkerRegistry>> published;
    RegistryWatcher watcher(
        *rig.store, true, fima::marker::kDefaultIdCount,
        [&](std::shared_ptr<const fima::detect::MarkerRegistry> r) { published.push_back(std::move(r)); },
        [](EventLevel, const std::string&, const std::string&) {});
    EXPECT_TRUE(watcher.poll());
    ASSERT_EQ(published.size(), 1U);
    EXPECT_EQ(published.back()->size(), 0U);
    auto sync = rig.sync();
    const std::string doc = document("v1", json::array({station("DAH-pattern"), station("ST-2")}));
    sync.onDocument(doc);
    EXPECT_TRUE(watcher.poll());
    ASSERT_EQ(published.size(), 2U);
    EXPECT_EQ(published.back()->payloads(), (std::vector<std::string>{"DAH-pattern", "ST-2"}));
    sync.onDocument(doc);
    EXPECT_FALSE(watcher.poll()) << "the same document again: no reload";
    sync.onDocument(document("v2", json::array({station("ST-2")})));
    EXPECT_TRUE(watcher.poll());
    EXPECT_EQ(published.back()->payloads(), std::vector<std::string>{"ST-2"});
    watcher.waitForWarmUp();
}

// The store's half alone: a document's entries are validated there too, all or nothing.
TEST(FleetRegistryStore, ReplaceRegistryRefusesBadEntriesWhole) {
    TempDir dir;
    auto store = fima::server::testing::openTestStore(dir);
    ASSERT_TRUE(store->addMarker({"ST-1", "", ""}).ok());
    auto r = store->replaceRegistry({MarkerEntry{"ST-2", "", ""}, MarkerEntry{"", "", ""}}, {"test", "v1", 0, 0});
    ASSERT_FALSE(r);
    EXPECT_EQ(r.error().message, "markers[1].payload: payload is empty");
    r = store->replaceRegistry({MarkerEntry{"ST-2", "", ""}}, {"test", "", 0, 0});
    ASSERT_FALSE(r);
    EXPECT_EQ(r.error().message, "version: empty");
    EXPECT_EQ(payloads(*store), std::vector<std::string>{"ST-1"});
    EXPECT_FALSE(*store->fleetRegistryRecord());
}
