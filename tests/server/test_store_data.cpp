// Calibrations, marker registry, event log, counters, backup and restore.
#include <gtest/gtest.h>

#include <algorithm>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <thread>

#include "core/common/csv.hpp"
#include "core/marker/marker_ids.hpp"
#include "server/store/calibration_json.hpp"
#include "server/store/event_retention.hpp"
#include "server/store/sqlite.hpp"
#include "server/store/store.hpp"
#include "tests/support/id_collisions.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"

using fima::server::CounterBatch;
using fima::server::EventExportFormat;
using fima::server::EventFilter;
using fima::server::EventLevel;
using fima::server::IdPair;
using fima::server::LogEvent;
using fima::server::Store;
using fima::server::testing::sampleCalibration;
using fima::server::testing::TempDir;
using nlohmann::json;

namespace {

using fima::testing::contains;

class StoreData : public ::testing::Test {
  protected:
    void SetUp() override {
        auto opened = Store::open(dir_.file("fima.db"));
        ASSERT_TRUE(opened) << opened.error().message;
        store_ = std::move(*opened);
    }
    TempDir dir_;
    std::unique_ptr<Store> store_;
};

constexpr int kK = fima::marker::kDefaultIdCount;

EventFilter oldestFirst() {
    EventFilter f;
    f.oldest_first = true;
    return f;
}

using fima::test::idsOf;

// Two payloads whose id pairs for K collide, and one whose pair differs from theirs.
struct Collision {
    std::string a, b, unique;
};
Collision findCollision() {
    const auto c = fima::test::findIdCollision("ST-", kK);
    if (!c) return {};
    return {c->first, c->second, "UNIQUE-STATION"};
}

} // namespace

// One summary of a stored calibration for the web API and fima config: what core/calib's parser
// reads from it, or why it cannot be used.
TEST(CalibrationSummary, WhatThePoseReadsOrWhyNot) {
    const auto good = fima::server::summarizeCalibration(sampleCalibration(1000));
    ASSERT_TRUE(good.usable) << good.problem;
    EXPECT_EQ(good.width, 1280);
    EXPECT_DOUBLE_EQ(good.fy, 1000);
    EXPECT_EQ(fima::server::describe(good), "1280x720 px, fx 1000.0, rms 0.210 px");
    auto broken = sampleCalibration();
    broken["camera_matrix"] = "none";
    const auto bad = fima::server::summarizeCalibration(broken);
    EXPECT_FALSE(bad.usable);
    EXPECT_TRUE(fima::server::describe(bad).starts_with("unusable: ")) << fima::server::describe(bad);
}

TEST_F(StoreData, CalibrationsAddActivateDelete) {
    auto first = store_->addCalibration("lens A", sampleCalibration(1000));
    ASSERT_TRUE(first) << first.error().message;
    auto second = store_->addCalibrationText("lens B", sampleCalibration(1100).dump(), true);
    ASSERT_TRUE(second) << second.error().message;
    EXPECT_EQ((*store_->activeCalibration())->id, *second);
    EXPECT_EQ(store_->calibration(*first)->calibration, sampleCalibration(1000));

    ASSERT_TRUE(store_->activateCalibration(*first));
    auto list = store_->calibrations();
    ASSERT_TRUE(list);
    ASSERT_EQ(list->size(), 2U);
    EXPECT_TRUE((*list)[0].active);
    EXPECT_FALSE((*list)[1].active);

    auto refused = store_->deleteCalibration(*first);
    ASSERT_FALSE(refused.ok());
    EXPECT_TRUE(contains(refused.error().message, "is the active one")) << refused.error().message;
    ASSERT_TRUE(store_->deleteCalibration(*second));
    EXPECT_FALSE(store_->deleteCalibration(*second).ok()); // gone
    EXPECT_FALSE(store_->activateCalibration(999).ok());
    EXPECT_TRUE(store_->activeCalibration()->has_value()); // the failed activation changed nothing

    // Validation: the name and every field the pose code relies on.
    EXPECT_TRUE(contains(store_->addCalibration("lens A", sampleCalibration()).error().message, "is taken"));
    EXPECT_FALSE(store_->addCalibration("", sampleCalibration()).ok());
    EXPECT_TRUE(contains(store_->addCalibrationText("x", "{not json").error().message, "not JSON"));
    auto bad = sampleCalibration();
    bad["format"] = "fima-calibration/2";
    EXPECT_TRUE(contains(store_->addCalibration("x", bad).error().message, "format"));
    bad = sampleCalibration();
    bad["camera_matrix"][0][0] = -5;
    EXPECT_TRUE(contains(store_->addCalibration("x", bad).error().message, "focal lengths"));
    bad = sampleCalibration();
    bad["distortion"] = {0.1, 0.2, 0.3};
    EXPECT_TRUE(contains(store_->addCalibration("x", bad).error().message, "4, 5, 8, 12 or 14"));
    bad = sampleCalibration();
    bad["camera_matrix"][1][2] = 5000;
    EXPECT_TRUE(contains(store_->addCalibration("x", bad).error().message, "principal point"));
    bad = sampleCalibration();
    bad.erase("rms_px");
    EXPECT_TRUE(contains(store_->addCalibration("x", bad).error().message, "rms_px"));
    EXPECT_EQ(store_->calibrations()->size(), 1U);
}

// Several cameras (schema v4, docs/store.md "Several cameras"): each camera's own camera, light
// and docking values and its own active calibration; the reader's keys are shared.
TEST_F(StoreData, EachCameraHasItsOwnSettingsAndCalibrations) {
    namespace setting = fima::server::setting;
    ASSERT_TRUE(store_->setSettings({{"camera.exposure_us", 1500}, {"pose.max_rms_px", 1.5}}));
    ASSERT_TRUE(store_->setSettings({{"camera.exposure_us", 4000}, {"light.driver", "simulated"}}, 2));
    EXPECT_EQ(store_->get(setting::kCameraExposureUs), 1500);
    EXPECT_EQ(store_->get(setting::kCameraExposureUs, 2), 4000);
    EXPECT_EQ(store_->get(setting::kCameraExposureUs, 3), 2000); // its default, not camera 1's
    EXPECT_EQ(store_->get(setting::kLightDriver, 2), "simulated");
    EXPECT_EQ(store_->get(setting::kLightDriver), "auto");
    EXPECT_EQ(store_->get(setting::kPoseMaxRmsPx, 2), 1.5); // the reader's: camera 1's value for all
    EXPECT_EQ(store_->settings(2)->at("camera.exposure_us"), 4000);
    EXPECT_EQ(store_->settings(2)->at("pose.max_rms_px"), 1.5);
    // Camera 2's listing is its own keys only.
    const auto listed = store_->listSettings(2);
    ASSERT_TRUE(listed);
    for (const auto& st : *listed)
        EXPECT_TRUE(st.spec->per_camera) << st.spec->key;
    const auto exposure = std::find_if(listed->begin(), listed->end(),
                                       [](const auto& st) { return st.spec->key == "camera.exposure_us"; });
    ASSERT_NE(exposure, listed->end());
    EXPECT_FALSE(exposure->is_default);
    // Refused: the reader's keys for another camera, cameras out of range; nothing stored then.
    auto shared = store_->setSettings({{"camera.exposure_us", 5000}, {"pose.max_rms_px", 2.0}}, 2);
    ASSERT_FALSE(shared);
    EXPECT_TRUE(contains(shared.error().message, "pose.max_rms_px is the reader's")) << shared.error().message;
    EXPECT_EQ(store_->get(setting::kCameraExposureUs, 2), 4000);
    for (int bad : {0, 5, -1}) {
        EXPECT_FALSE(store_->setSetting("camera.exposure_us", 3000, bad));
        EXPECT_FALSE(store_->setting("camera.exposure_us", bad));
        EXPECT_FALSE(store_->activeCalibration(bad));
        EXPECT_FALSE(store_->addCalibration("bad camera", sampleCalibration(), false, bad));
    }
    ASSERT_TRUE(store_->resetSetting("camera.exposure_us", 2));
    EXPECT_EQ(store_->get(setting::kCameraExposureUs, 2), 2000);
    EXPECT_EQ(store_->get(setting::kCameraExposureUs), 1500);

    // Calibrations: one active per camera; activating one leaves the other cameras' alone.
    auto front = store_->addCalibration("front lens", sampleCalibration(1000), true);
    auto rear = store_->addCalibration("rear lens", sampleCalibration(1100), true, 2);
    auto rear2 = store_->addCalibration("rear lens 2", sampleCalibration(1200), false, 2);
    ASSERT_TRUE(front && rear && rear2);
    EXPECT_EQ((*store_->activeCalibration())->name, "front lens");
    EXPECT_EQ((*store_->activeCalibration(2))->name, "rear lens");
    EXPECT_FALSE(store_->activeCalibration(3)->has_value());
    ASSERT_TRUE(store_->activateCalibration(*rear2));
    EXPECT_EQ((*store_->activeCalibration(2))->name, "rear lens 2");
    EXPECT_EQ((*store_->activeCalibration())->name, "front lens");
    EXPECT_EQ(store_->calibration(*rear2)->camera, 2);
    // A name is unique across cameras.
    EXPECT_FALSE(store_->addCalibration("front lens", sampleCalibration(), false, 2));

    // A backup carries both, and restores them.
    auto exported = store_->exportConfiguration();
    ASSERT_TRUE(exported);
    ASSERT_TRUE(store_->setSetting("camera.exposure_us", 7000, 2));
    ASSERT_TRUE(store_->importConfiguration(*exported));
    EXPECT_EQ(store_->get(setting::kLightDriver, 2), "simulated");
    EXPECT_EQ(store_->get(setting::kCameraExposureUs, 2), 2000);
    EXPECT_EQ((*store_->activeCalibration(2))->name, "rear lens 2");
    json doc = *exported;
    doc["camera_settings"]["5"] = json::object();
    EXPECT_TRUE(contains(store_->importConfiguration(doc).error().message, "camera_settings.5"));
    doc = *exported;
    doc["camera_settings"]["2"]["log.level"] = "debug";
    EXPECT_TRUE(contains(store_->importConfiguration(doc).error().message, "log.level is the reader's"));
    doc = *exported;
    doc.erase("camera_settings"); // a backup from before several cameras
    for (auto& c : doc["calibrations"])
        c.erase("camera");
    auto old = store_->importConfiguration(doc);
    ASSERT_FALSE(old); // every calibration is camera 1's then: two active
    EXPECT_TRUE(contains(old.error().message, "2 of camera 1 are active")) << old.error().message;
}

TEST_F(StoreData, MarkerRegistryCrud) {
    ASSERT_TRUE(store_->addMarker({"ST-042", "Press 4", "north side"}));
    EXPECT_TRUE(contains(store_->addMarker({"ST-042", "again", ""}).error().message, "already registered"));
    EXPECT_FALSE(store_->addMarker({"", "empty", ""}).ok());
    EXPECT_FALSE(store_->addMarker({std::string("a\xff"), "bad utf-8", ""}).ok());
    EXPECT_FALSE(store_->addMarker({std::string(256, 'p'), "too long", ""}).ok());
    const auto generation = store_->registryGeneration();
    ASSERT_TRUE(store_->updateMarker({"ST-042", "Press 4 (moved)", ""}));
    EXPECT_GT(store_->registryGeneration(), generation);
    EXPECT_EQ((*store_->marker("ST-042"))->name, "Press 4 (moved)");
    EXPECT_FALSE(store_->updateMarker({"ST-999", "x", ""}).ok());
    ASSERT_TRUE(store_->deleteMarker("ST-042"));
    EXPECT_FALSE(store_->marker("ST-042")->has_value());
    EXPECT_FALSE(store_->deleteMarker("ST-042").ok());
}

TEST_F(StoreData, CsvImportIsAllOrNothingWithLineNumbers) {
    ASSERT_TRUE(store_->addMarker({"ST-001", "existing", ""}));
    struct Case {
        std::string csv;
        std::string expect;
    };
    const Case cases[] = {
        {"payload,name,note\nST-010,Bay 10,\nST-011,Bay 11,\n,Bay 12,\n", "line 4: payload: "},
        {"ST-010,a\nST-011,b,c,d\n", "line 2: 4 fields"},
        {"ST-010,a\n\nST-011,b\nST-010,c\n", "line 4: payload 'ST-010' appears twice"},
        {"ST-010,a\nST-001,b\n", "line 2: payload 'ST-001' is already registered"},
        {"ST-010,a,\"multi\nline note\"\nST-011,\"a\x01\"\n", "line 3: name: holds a control character"},
        {"ST-010,\"unterminated\n", "CSV: "},
    };
    for (const auto& c : cases) {
        auto r = store_->importMarkersCsv(c.csv);
        ASSERT_FALSE(r.ok()) << c.csv;
        EXPECT_TRUE(contains(r.error().message, c.expect)) << r.error().message << " | expected " << c.expect;
        EXPECT_EQ(store_->markers()->size(), 1U) << "a failed import left rows behind: " << c.csv;
    }
    auto ok = store_->importMarkersCsv("payload,name,note\nST-010,Bay 10,\"quoted, with comma\"\nST-011\n");
    ASSERT_TRUE(ok) << ok.error().message;
    EXPECT_EQ(ok->added, 2);
    EXPECT_EQ((*store_->marker("ST-010"))->note, "quoted, with comma");
    auto updated = store_->importMarkersCsv("ST-001,renamed\nST-012,new\n", true);
    ASSERT_TRUE(updated) << updated.error().message;
    EXPECT_EQ(updated->updated, 1);
    EXPECT_EQ(updated->added, 1);
    EXPECT_EQ((*store_->marker("ST-001"))->name, "renamed");
}

TEST_F(StoreData, IdPairLookupFindsEveryMatchAndReportsCollisions) {
    const Collision c = findCollision();
    ASSERT_FALSE(c.a.empty()) << "no colliding payloads found";
    ASSERT_NE(idsOf(c.unique), idsOf(c.a));
    for (const auto& p : {c.a, c.b, c.unique})
        ASSERT_TRUE(store_->addMarker({p, "station " + p, ""}));

    auto ambiguous = store_->payloadsForIds(idsOf(c.a), kK);
    ASSERT_TRUE(ambiguous);
    EXPECT_EQ(*ambiguous, (std::vector<std::string>{std::min(c.a, c.b), std::max(c.a, c.b)}));
    auto one = store_->payloadsForIds(idsOf(c.unique), kK);
    ASSERT_TRUE(one);
    EXPECT_EQ(*one, std::vector<std::string>{c.unique});
    const IdPair swapped{idsOf(c.unique).bottom_left, idsOf(c.unique).top_right}; // the pair is ordered
    if (swapped != idsOf(c.unique) && swapped != idsOf(c.a)) {
        EXPECT_TRUE(store_->payloadsForIds(swapped, kK)->empty());
    }

    auto collisions = store_->idCollisions(kK);
    ASSERT_TRUE(collisions);
    ASSERT_EQ(collisions->size(), 1U);
    EXPECT_EQ((*collisions)[0].ids, idsOf(c.a));
    EXPECT_EQ((*collisions)[0].payloads.size(), 2U);
    EXPECT_FALSE(store_->idCollisions(1).ok()); // a bad K
    ASSERT_TRUE(store_->deleteMarker(c.b));
    EXPECT_TRUE(store_->idCollisions(kK)->empty());
    EXPECT_EQ(*store_->payloadsForIds(idsOf(c.a), kK), std::vector<std::string>{c.a});
}

TEST_F(StoreData, EventLogFilterRetentionAndExport) {
    constexpr std::int64_t kDay = 86'400'000;
    const std::int64_t now = 100 * kDay;
    std::vector<LogEvent> events;
    events.reserve(50);
    for (int i = 0; i < 50; ++i) { // one event every 12 hours, the newest at `now`
        events.push_back({0, now - (49 - i) * kDay / 2, i % 5 == 0 ? EventLevel::Error : EventLevel::Info,
                          i % 2 == 0 ? "camera" : "modbus", "event " + std::to_string(i),
                          i == 49 ? std::optional<json>(json{{"k", "v,\"q\""}}) : std::nullopt});
    }
    ASSERT_TRUE(store_->appendEvents(events));
    EXPECT_FALSE(store_->appendEvent({0, now, EventLevel::Info, "", "no source", {}}).ok());

    auto errors = store_->events([] {
        EventFilter f;
        f.min_level = EventLevel::Error;
        return f;
    }());
    ASSERT_TRUE(errors);
    EXPECT_EQ(errors->size(), 10U);
    auto camera = store_->events([&] {
        EventFilter f;
        f.from_ms = now - 5 * kDay;
        f.source = "camera";
        f.limit = 3;
        return f;
    }());
    ASSERT_TRUE(camera);
    ASSERT_EQ(camera->size(), 3U);
    EXPECT_EQ((*camera)[0].message, "event 48"); // newest first
    EXPECT_EQ((*camera)[2].message, "event 44");
    EXPECT_FALSE(store_
                     ->events([] {
                         EventFilter f;
                         f.limit = 0;
                         return f;
                     }())
                     .ok());

    // Retention: 10 days keeps the last 21 events (days 90..100 at 12 h steps), 15 rows keeps 15.
    auto pruned = store_->pruneEvents(now, 10, 15);
    ASSERT_TRUE(pruned) << pruned.error().message;
    EXPECT_EQ(pruned->deleted_by_age, 29);
    EXPECT_EQ(pruned->deleted_by_count, 6);
    auto left = store_->events(oldestFirst());
    ASSERT_EQ(left->size(), 15U);
    EXPECT_EQ(left->front().message, "event 35");
    EXPECT_EQ(left->back().message, "event 49");
    // With the settings: log.retention_days (30) and log.max_rows (100000) delete nothing more.
    EXPECT_EQ(store_->pruneEvents(now)->deleted_by_age, 0);
    ASSERT_TRUE(store_->setSetting("log.retention_days", 1));
    EXPECT_EQ(store_->pruneEvents(now)->deleted_by_age, 12); // 3 left: now - 1 day .. now

    auto jsonl = store_->exportEvents(oldestFirst(), EventExportFormat::JsonLines);
    ASSERT_TRUE(jsonl);
    std::vector<json> lines;
    std::size_t start = 0;
    for (std::size_t end; (end = jsonl->find('\n', start)) != std::string::npos; start = end + 1)
        lines.push_back(json::parse(jsonl->substr(start, end - start)));
    ASSERT_EQ(lines.size(), 3U);
    EXPECT_EQ(lines[2]["message"], "event 49");
    EXPECT_EQ(lines[2]["level"], "info");
    EXPECT_EQ(lines[2]["data"]["k"], "v,\"q\"");
    EXPECT_EQ(lines[2]["time_utc"], "1970-04-11T00:00:00.000Z");

    auto csv = store_->exportEvents(oldestFirst(), EventExportFormat::Csv);
    ASSERT_TRUE(csv);
    auto rows = fima::parseCsv(*csv);
    ASSERT_TRUE(rows);
    ASSERT_EQ(rows->size(), 4U);
    EXPECT_EQ((*rows)[0].fields[0], "id");
    EXPECT_EQ((*rows)[3].fields[5], "event 49");
    EXPECT_EQ(json::parse((*rows)[3].fields[6])["k"], "v,\"q\"");
}

// Retention and clock steps (docs/store.md §5). The service's clocks are given here: the wall
// clock as each event's time_ms and the retention clock's start, the monotonic one as `steady`.
namespace {
constexpr std::int64_t kDayMs = 86'400'000;
using Steady = fima::server::EventRetentionClock::Clock;
constexpr std::chrono::milliseconds kThirtyDays{30 * kDayMs};

std::vector<LogEvent> eventsAt(std::int64_t from_ms, std::int64_t step_ms, int n, const std::string& source) {
    std::vector<LogEvent> out;
    out.reserve(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i)
        out.push_back({0, from_ms + i * step_ms, EventLevel::Info, source, "event " + std::to_string(i), {}});
    return out;
}

std::size_t countOf(const Store& store, const std::string& source) {
    EventFilter f;
    f.source = source;
    f.limit = 1'000'000;
    return store.events(f)->size();
}
} // namespace

TEST_F(StoreData, AForwardClockStepPastTheRetentionDoesNotEmptyTheLog) {
    const std::int64_t t = 1000 * kDayMs; // the true time at the start; 20 days of events before it
    ASSERT_TRUE(store_->appendEvents(eventsAt(t - 20 * kDayMs, kDayMs, 20, "before")));
    const Steady::time_point start{};
    fima::server::EventRetentionClock clock(*store_->eventLogEnd(), t, start);
    // The system clock steps 60 days ahead while the service runs: its new events carry it.
    ASSERT_TRUE(store_->appendEvents(eventsAt(t + 60 * kDayMs, 1000, 5, "after")));
    const Steady::time_point hour_later = start + std::chrono::hours(1);
    auto pruned = store_->pruneEvents(clock.limit(hour_later, store_->eventLogEnd()->last_id, kThirtyDays), 100000);
    ASSERT_TRUE(pruned) << pruned.error().message;
    EXPECT_EQ(pruned->deleted_by_age, 0);
    EXPECT_EQ(countOf(*store_, "before"), 20U);
    // What the wall clock alone did (the old rule): every earlier event gone.
    auto by_wall = store_->pruneEvents(t + 60 * kDayMs, 30, 100000);
    ASSERT_TRUE(by_wall);
    EXPECT_EQ(by_wall->deleted_by_age, 20);
}

TEST_F(StoreData, ABackwardClockStepDoesNotDeleteTheNewEventsItStamped) {
    const std::int64_t t = 1000 * kDayMs;
    ASSERT_TRUE(store_->appendEvents(eventsAt(t - 40 * kDayMs, kDayMs, 40, "before"))); // 40 days
    const Steady::time_point start{};
    fima::server::EventRetentionClock clock(*store_->eventLogEnd(), t, start);
    // The clock steps 90 days back: the new events look 90 days old.
    ASSERT_TRUE(store_->appendEvents(eventsAt(t - 90 * kDayMs, 1000, 5, "after")));
    auto pruned = store_->pruneEvents(
        clock.limit(start + std::chrono::hours(1), store_->eventLogEnd()->last_id, kThirtyDays), 100000);
    ASSERT_TRUE(pruned);
    EXPECT_EQ(countOf(*store_, "after"), 5U) << "this run's events are aged on the monotonic clock";
    EXPECT_EQ(countOf(*store_, "before"), 30U) << "the earlier ones by their time: 10 were older than 30 days";
    EXPECT_EQ(pruned->deleted_by_age, 10);
}

TEST_F(StoreData, AClockAheadAtTheStartDoesNotAgeTheEarlierEvents) {
    const std::int64_t t = 1000 * kDayMs;
    ASSERT_TRUE(store_->appendEvents(eventsAt(t - 20 * kDayMs, kDayMs, 20, "before")));
    // The service starts with the clock a year ahead (an RTC set wrong): the earlier events are
    // aged from the newest of them, not from that clock.
    const Steady::time_point start{};
    fima::server::EventRetentionClock clock(*store_->eventLogEnd(), t + 365 * kDayMs, start);
    auto pruned = store_->pruneEvents(clock.limit(start, store_->eventLogEnd()->last_id, kThirtyDays), 100000);
    ASSERT_TRUE(pruned);
    EXPECT_EQ(pruned->deleted_by_age, 0);
    // Running 15 days (monotonic) ages them 15 days from the newest (a day old): 4 are then older
    // than 30 days and go.
    pruned = store_->pruneEvents(
        clock.limit(start + std::chrono::hours(24 * 15), store_->eventLogEnd()->last_id, kThirtyDays), 100000);
    ASSERT_TRUE(pruned);
    EXPECT_EQ(pruned->deleted_by_age, 4);
}

TEST_F(StoreData, ThisRunsEventsGoOnceTheMonotonicClockSaysTheyAreOlderThanTheRetention) {
    const Steady::time_point start{};
    fima::server::EventRetentionClock clock(*store_->eventLogEnd(), 1000 * kDayMs, start);
    // 40 days of running, an event an hour, a prune an hour, the wall clock stuck at one time.
    std::int64_t deleted = 0;
    for (int hour = 0; hour < 40 * 24; ++hour) {
        ASSERT_TRUE(store_->appendEvent({0, 1000 * kDayMs, EventLevel::Info, "run", "h" + std::to_string(hour), {}}));
        const auto age = clock.limit(start + std::chrono::hours(hour), store_->eventLogEnd()->last_id, kThirtyDays);
        auto pruned = store_->pruneEvents(age, 100000);
        ASSERT_TRUE(pruned);
        deleted += pruned->deleted_by_age;
    }
    // About 30 days' worth stay: each event goes at most 1/256 of the retention (2.8 h) late.
    const auto kept = static_cast<std::int64_t>(countOf(*store_, "run"));
    EXPECT_GE(kept, 30 * 24);
    EXPECT_LE(kept, 30 * 24 + 4);
    EXPECT_EQ(kept + deleted, 40 * 24);
    EXPECT_LE(clock.marks(), 260U);
}

TEST_F(StoreData, MaxRowsKeepsTheNewestAppendedWhateverTheirTimes) {
    // Appended newest time first (a clock stepped back between them): max_rows keeps the last appended.
    ASSERT_TRUE(store_->appendEvents(eventsAt(2000 * kDayMs, 1000, 10, "first")));
    ASSERT_TRUE(store_->appendEvents(eventsAt(1000 * kDayMs, 1000, 10, "second")));
    auto pruned = store_->pruneEvents(fima::server::EventAgeLimit{}, 10);
    ASSERT_TRUE(pruned);
    EXPECT_EQ(pruned->deleted_by_count, 10);
    EXPECT_EQ(countOf(*store_, "second"), 10U);
    EXPECT_EQ(countOf(*store_, "first"), 0U);
    // The newest event is never deleted by age, so that ids go on from it.
    fima::server::EventAgeLimit everything;
    everything.before_ms = std::numeric_limits<std::int64_t>::max();
    ASSERT_TRUE(store_->pruneEvents(everything, 10));
    EXPECT_EQ(countOf(*store_, "second"), 1U);
}

TEST_F(StoreData, CountersAddInBatches) {
    CounterBatch batch;
    for (int i = 0; i < 1000; ++i)
        batch.add(i % 10 == 0 ? "no_reads" : "reads");
    batch.add("uptime_s", 10);
    ASSERT_TRUE(batch.flush(*store_));
    EXPECT_TRUE(batch.pending().empty());
    batch.add("reads", 5);
    ASSERT_TRUE(batch.flush(*store_));
    auto counters = store_->counters();
    ASSERT_TRUE(counters);
    EXPECT_EQ(counters->at("reads"), 905U);
    EXPECT_EQ(counters->at("no_reads"), 100U);
    EXPECT_EQ(counters->at("uptime_s"), 10U);
    // A refused flush keeps its deltas for the next one.
    batch.add("Bad Name");
    EXPECT_FALSE(batch.flush(*store_).ok());
    EXPECT_EQ(batch.pending().at("Bad Name"), 1U);
    EXPECT_EQ(store_->counters()->at("reads"), 905U);
}

TEST_F(StoreData, BackupRestoreRoundTripAndAFailedRestoreChangesNothing) {
    ASSERT_TRUE(store_->setSettings({{"camera.fps", 30}, {"light.mode", "on"}}));
    ASSERT_TRUE(store_->addCalibration("lens A", sampleCalibration(1000), true));
    ASSERT_TRUE(store_->addCalibration("lens B", sampleCalibration(1200)));
    ASSERT_TRUE(store_->importMarkersCsv("ST-1,Bay 1,n1\nST-2,Bay 2,\nST-3,,\n"));
    auto exported = store_->exportConfiguration();
    ASSERT_TRUE(exported) << exported.error().message;
    EXPECT_EQ((*exported)["format"], "fima-config/1");

    // Into a second store, through text (as a download and upload would go).
    TempDir other_dir;
    auto other = Store::open(other_dir.file("fima.db"));
    ASSERT_TRUE(other);
    ASSERT_TRUE((*other)->setSetting("camera.width", 640)); // replaced by the restore
    ASSERT_TRUE((*other)->addMarker({"OLD", "", ""}));
    auto restored = (*other)->importConfiguration(json::parse(exported->dump()));
    ASSERT_TRUE(restored) << restored.error().message;
    auto again = (*other)->exportConfiguration();
    ASSERT_TRUE(again);
    (*exported).erase("exported_ms");
    (*again).erase("exported_ms");
    EXPECT_EQ(*again, *exported);
    EXPECT_EQ(*(*other)->setting(fima::server::setting::kCameraWidth), 1280);
    EXPECT_EQ((*(*other)->activeCalibration())->name, "lens A");

    // Failed restores: one bad part anywhere, and the previous state stays whole.
    const auto before = *store_->exportConfiguration();
    auto expectRefused = [&](const json& doc, const std::string& expect) {
        auto s = store_->importConfiguration(doc);
        ASSERT_FALSE(s.ok()) << expect;
        EXPECT_TRUE(contains(s.error().message, expect)) << s.error().message;
        auto after = *store_->exportConfiguration();
        after.erase("exported_ms");
        auto b = before;
        b.erase("exported_ms");
        EXPECT_EQ(after, b) << "state changed by a failed restore: " << expect;
    };
    json doc = before;
    doc["markers"].push_back({{"payload", ""}});
    expectRefused(doc, "markers[3].payload");
    doc = before;
    doc["settings"]["camera.fps"] = 1000;
    expectRefused(doc, "settings: camera.fps");
    doc = before;
    doc["calibrations"][1]["active"] = true;
    expectRefused(doc, "2 of camera 1 are active");
    doc = before;
    doc["format"] = "something-else";
    expectRefused(doc, "format");
    // Valid part by part, refused by the database half-way (a repeated calibration name): the
    // transaction had already deleted and re-inserted rows, and rolls all of it back.
    doc = before;
    doc["calibrations"][1]["name"] = "lens A";
    expectRefused(doc, "restore failed, nothing changed: ");
}

TEST_F(StoreData, OnlineBackupCopiesTheWholeFile) {
    ASSERT_TRUE(store_->setSetting("camera.fps", 42));
    ASSERT_TRUE(store_->addMarker({"ST-7", "Bay 7", ""}));
    ASSERT_TRUE(store_->appendEvent({0, 1, EventLevel::Info, "test", "before backup", {}}));
    const auto copy = dir_.file("backup.db");
    ASSERT_TRUE(store_->backupDatabase(copy));
    EXPECT_FALSE(store_->backupDatabase(store_->path()).ok());
    ASSERT_TRUE(store_->setSetting("camera.fps", 43)); // the store goes on; the copy keeps 42
    auto opened = Store::open(copy);
    ASSERT_TRUE(opened) << opened.error().message;
    EXPECT_EQ(*(*opened)->setting(fima::server::setting::kCameraFps), 42);
    EXPECT_TRUE((*opened)->marker("ST-7")->has_value());
    EXPECT_EQ((*opened)->events({})->size(), 1U);
    EXPECT_TRUE((*opened)->integrityCheck());
    EXPECT_FALSE(std::filesystem::exists(copy + ".partial"));
}

TEST_F(StoreData, JsonBeyondTheLimitsIsNeitherStoredNorReadBackDeep) {
    // Whoever built the value: the store takes no calibration, setting or restore nested deeper
    // than 64 (core/common/bounded_json.hpp), so what it holds is safe to dump.
    json deep = 1;
    for (int i = 0; i < 70; ++i)
        deep = json::array({std::move(deep)});
    json calibration = sampleCalibration();
    calibration["extra"] = deep;
    auto added = store_->addCalibration("deep", calibration, false);
    ASSERT_FALSE(added);
    EXPECT_EQ(added.error().message, "calibration: JSON nested deeper than 64 levels");
    auto text = store_->addCalibrationText("deep", "{\"a\":" + std::string(100'000, '['), false);
    ASSERT_FALSE(text);
    EXPECT_EQ(text.error().message, "calibration: JSON nested deeper than 64 levels");
    EXPECT_TRUE(contains(store_->setSetting("docking.geometry", deep).error().message,
                         "docking.geometry: JSON nested deeper than 64 levels"));
    json doc = *store_->exportConfiguration();
    doc["calibrations"] = json::array({{{"name", "deep"}, {"calibration", calibration}}});
    auto restored = store_->importConfiguration(doc);
    ASSERT_FALSE(restored);
    EXPECT_EQ(restored.error().message, "configuration: JSON nested deeper than 64 levels");
    EXPECT_TRUE(store_->calibrations()->empty());

    // A row written past the store's checks (an older build, by hand) with a field 500 deep, which
    // SQLite's json_valid takes: read back as null (unusable), never as a deep value.
    ASSERT_TRUE(store_->addCalibration("plain", sampleCalibration(), false));
    {
        auto db = fima::server::SqliteDatabase::open(dir_.file("fima.db"), {});
        ASSERT_TRUE(db) << db.error().message;
        std::string stored = sampleCalibration().dump();
        stored.pop_back();
        stored += ",\"extra\":" + std::string(500, '[') + std::string(500, ']') + "}";
        ASSERT_TRUE(db->run("UPDATE calibrations SET calibration = ? WHERE name = 'plain'", stored));
    }
    auto list = store_->calibrations();
    ASSERT_TRUE(list);
    ASSERT_EQ(list->size(), 1U);
    EXPECT_TRUE(list->front().calibration.is_null());
    EXPECT_EQ(json(*store_->exportConfiguration())["calibrations"][0]["calibration"].dump(), "null");
}

// The store's file removed under the running process: every change is refused before it is
// acknowledged (it would go to the unlinked file and be lost at the next start), reads go on from
// the file opened, and a login is kept in memory. Moved back, changes work again.
TEST_F(StoreData, AFileRemovedUnderTheStoreRefusesEveryChangeAndReadsOn) {
    const std::string path = dir_.file("fima.db");
    ASSERT_TRUE(store_->setSetting("camera.fps", 25));
    ASSERT_TRUE(store_->addUser({"admin", "pbkdf2-sha256$1$s$h", fima::server::UserRole::Admin, 0, 0}));
    EXPECT_EQ(store_->recheck().health, fima::server::StoreHealth::Ok);
    ASSERT_EQ(std::rename(path.c_str(), (path + ".away").c_str()), 0);
    auto refused = store_->setSetting("camera.fps", 30);
    ASSERT_FALSE(refused.ok());
    EXPECT_TRUE(contains(refused.error().message,
                         path + ": changing settings refused: the store file was removed or replaced under the "
                                "running reader: restart the reader"))
        << refused.error().message;
    EXPECT_TRUE(contains(refused.error().message, "nothing of this change was saved"));
    const auto c = store_->condition();
    EXPECT_EQ(c.health, fima::server::StoreHealth::FileGone);
    EXPECT_EQ(std::string(fima::server::storeHealthName(c.health)), "file_gone");
    EXPECT_FALSE(contains(c.problem, path)) << c.problem; // said without the path
    EXPECT_FALSE(store_->addMarker({"ST-001", "", "", 0, 0}).ok());
    EXPECT_FALSE(store_->appendEvent({0, 1, EventLevel::Info, "test", "lost", {}}).ok());
    EXPECT_FALSE(store_->addToCounters({{"frames", 1}}).ok());
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraFps), 25);
    EXPECT_TRUE(store_->addSession({"h1", "admin", "c1", 1000, 4'000'000'000'000}));
    EXPECT_TRUE(store_->session("h1", 2000)->has_value());
    EXPECT_TRUE(store_->deleteSession("h1"));
    EXPECT_FALSE(store_->session("h1", 2000)->has_value());

    ASSERT_EQ(std::rename((path + ".away").c_str(), path.c_str()), 0);
    EXPECT_EQ(store_->recheck().health, fima::server::StoreHealth::Ok);
    EXPECT_TRUE(store_->setSetting("camera.fps", 30));
    store_.reset();
    auto again = Store::open(path);
    ASSERT_TRUE(again) << again.error().message;
    EXPECT_EQ(*(*again)->setting(fima::server::setting::kCameraFps), 30);
    EXPECT_TRUE((*again)->markers()->empty());
}

// `mv backup.db fima.db` under the running process: the path names another file (device and
// inode differ). Changes are refused; after a restart the store is the backup, the WAL of the
// replaced file applied to nothing, and whatever was acknowledged before the backup was made is there.
TEST_F(StoreData, AFileReplacedUnderTheStoreRefusesEveryChangeAndTheBackupOpensIntact) {
    const std::string path = dir_.file("fima.db");
    const std::string backup = dir_.file("backup.db");
    ASSERT_TRUE(store_->addMarker({"ST-001", "before the backup", "", 0, 0}));
    ASSERT_TRUE(store_->backupDatabase(backup));
    ASSERT_TRUE(store_->addMarker({"ST-002", "after the backup", "", 0, 0}));
    ASSERT_EQ(std::rename(backup.c_str(), path.c_str()), 0);
    auto refused = store_->addMarker({"ST-003", "after the swap", "", 0, 0});
    ASSERT_FALSE(refused.ok());
    EXPECT_TRUE(contains(refused.error().message, "removed or replaced")) << refused.error().message;
    EXPECT_EQ(store_->condition().health, fima::server::StoreHealth::FileGone);
    EXPECT_EQ(store_->markers()->size(), 2U); // reads from the file it opened
    // Once found, the WAL was emptied into the replaced file: nothing of it applies to the backup.
    EXPECT_EQ(std::filesystem::file_size(path + "-wal"), 0U);
    store_.reset();
    auto restarted = Store::open(path);
    ASSERT_TRUE(restarted) << restarted.error().message;
    EXPECT_TRUE((*restarted)->integrityCheck());
    const auto markers = (*restarted)->markers();
    ASSERT_EQ(markers->size(), 1U);
    EXPECT_EQ(markers->front().payload, "ST-001");
}

// A file swapped between the check before a change and its commit (here while the change waits
// for another connection's write lock): the commit guard refuses it, so it is not acknowledged.
TEST_F(StoreData, AFileReplacedDuringAChangeIsRefusedAtItsCommit) {
    const std::string path = dir_.file("fima.db");
    ASSERT_TRUE(store_->backupDatabase(dir_.file("other.db")));
    auto blocker = fima::server::SqliteDatabase::open(path, {});
    ASSERT_TRUE(blocker) << blocker.error().message;
    ASSERT_TRUE(blocker->exec("BEGIN IMMEDIATE"));
    std::thread swap([&] {
        std::this_thread::sleep_for(std::chrono::milliseconds(300)); // the change is waiting for the lock
        std::rename(dir_.file("other.db").c_str(), path.c_str());
        static_cast<void>(blocker->exec("ROLLBACK"));
    });
    CounterBatch batch;
    batch.add("frames", 5);
    auto refused = batch.flush(*store_); // checked before the swap, committed after it
    swap.join();
    ASSERT_FALSE(refused.ok());
    EXPECT_TRUE(contains(refused.error().message, "refused at its commit")) << refused.error().message;
    EXPECT_EQ(batch.pending().at("frames"), 5U); // kept for a later flush
    EXPECT_EQ(store_->condition().health, fima::server::StoreHealth::FileGone);
    EXPECT_TRUE(store_->counters()->empty()); // rolled back in the file opened too
}
