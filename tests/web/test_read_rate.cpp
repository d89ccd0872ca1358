// The read-rate comparison after a live camera change (web/read_rate.hpp) and the values in
// effect against the stored ones (web/running_settings.hpp), as pure functions and with times
// passed in: no test here waits.
#include <gtest/gtest.h>

#include "server/store/settings.hpp"
#include "web/read_rate.hpp"
#include "web/running_settings.hpp"

using fima::server::SettingMap;
using fima::web::RateClock;
using fima::web::ReadCounts;
using fima::web::readRateFell;
using fima::web::ReadRateHistory;
using fima::web::ReadRateWatch;
using std::chrono::seconds;

namespace {

TEST(ReadRate, AFallOfMoreThanTheMarginIsADrop) {
    const auto drop = readRateFell({600, 0}, {162, 438}); // 100% -> 27%
    ASSERT_TRUE(drop);
    EXPECT_DOUBLE_EQ(drop->before, 1.0);
    EXPECT_DOUBLE_EQ(drop->after, 0.27);
    EXPECT_EQ(fima::web::readRateText(*drop, {{"camera.height", 360}, {"camera.width", 640}}),
              "read rate fell from 100% to 27% after camera.height 360, camera.width 640");
}

TEST(ReadRate, ARateThatHoldsRisesOrMovesALittleIsNone) {
    EXPECT_FALSE(readRateFell({600, 0}, {600, 0}));
    EXPECT_FALSE(readRateFell({300, 300}, {600, 0}));
    EXPECT_FALSE(readRateFell({600, 0}, {552, 48})) << "92%: within the margin";
    EXPECT_TRUE(readRateFell({600, 0}, {500, 100})) << "83%: past it";
    EXPECT_FALSE(readRateFell({0, 600}, {0, 600})) << "nothing read before: nothing can fall";
}

TEST(ReadRate, TooFewFramesInEitherWindowSayNothing) {
    EXPECT_FALSE(readRateFell({19, 0}, {0, 100}));
    EXPECT_FALSE(readRateFell({100, 0}, {0, 19}));
    EXPECT_TRUE(readRateFell({20, 0}, {0, 20}));
    fima::web::ReadRateRule strict;
    strict.min_frames = 100;
    EXPECT_FALSE(readRateFell({50, 0}, {0, 50}, strict));
}

TEST(ReadRateHistory, CountsBetweenTwoTimesFromTheNearestSamples) {
    ReadRateHistory h;
    const RateClock::time_point t0{};
    for (int s = 0; s <= 20; ++s)
        h.add(t0 + seconds(s), ReadCounts{static_cast<std::uint64_t>(60 * s), static_cast<std::uint64_t>(s)});
    const auto w = h.between(t0 + seconds(5), t0 + seconds(15));
    ASSERT_TRUE(w);
    EXPECT_EQ(w->reads, 600U);
    EXPECT_EQ(w->no_reads, 10U);
    // Before the first sample: from the first one.
    const auto early = h.between(t0 - seconds(10), t0 + seconds(3));
    ASSERT_TRUE(early);
    EXPECT_EQ(early->reads, 180U);
    EXPECT_FALSE(h.between(t0 - seconds(10), t0 - seconds(5))) << "one sample only: no window";
}

TEST(ReadRateHistory, CountersThatWentDownStartAgain) {
    ReadRateHistory h;
    const RateClock::time_point t0{};
    h.add(t0, {1000, 0});
    h.add(t0 + seconds(1), {1060, 0});
    h.add(t0 + seconds(2), {10, 0}); // the pipeline restarted
    EXPECT_FALSE(h.between(t0, t0 + seconds(2)));
    h.add(t0 + seconds(3), {70, 0});
    EXPECT_EQ(h.between(t0, t0 + seconds(3))->reads, 60U);
}

TEST(ReadRateHistory, KeepsOnlyItsSpan) {
    ReadRateHistory h(seconds(10));
    const RateClock::time_point t0{};
    for (int s = 0; s <= 30; ++s)
        h.add(t0 + seconds(s), {static_cast<std::uint64_t>(s), 0});
    EXPECT_EQ(*h.oldest(), t0 + seconds(20));
}

// 60 frames a second, every one read until `change`, then `after_rate` of them.
void feed(ReadRateWatch& watch, int camera, RateClock::time_point t0, int from_s, int to_s, double after_rate,
          int change_s, ReadCounts& total) {
    for (int s = from_s; s <= to_s; ++s) {
        if (s > 0) {
            const auto read = s <= change_s ? 60U : static_cast<std::uint64_t>(60 * after_rate);
            total.reads += read;
            total.no_reads += 60 - read;
        }
        watch.sample(camera, t0 + seconds(s), total);
    }
}

TEST(ReadRateWatch, WarnsOnceWhenTheRateFellAfterAChangeWithThePreviousValues) {
    ReadRateWatch watch(2, seconds(10));
    const RateClock::time_point t0{};
    ReadCounts total;
    feed(watch, 2, t0, 0, 12, 0.27, 12, total);
    watch.changed(2, t0 + seconds(12), {{"camera.width", 1280}}, {{"camera.width", 640}});
    feed(watch, 2, t0, 13, 21, 0.27, 12, total);
    EXPECT_TRUE(watch.poll(t0 + seconds(21), 0).empty()) << "the window after is not over";
    feed(watch, 2, t0, 22, 22, 0.27, 12, total);
    const auto raised = watch.poll(t0 + seconds(22), 1234);
    ASSERT_EQ(raised.size(), 1U);
    EXPECT_EQ(raised[0].camera, 2);
    EXPECT_EQ(raised[0].time_ms, 1234);
    EXPECT_EQ(raised[0].previous, (SettingMap{{"camera.width", 1280}}));
    EXPECT_NEAR(raised[0].drop.before, 1.0, 1e-9);
    EXPECT_NEAR(raised[0].drop.after, 0.27, 0.01);
    EXPECT_EQ(raised[0].text, "read rate fell from 100% to 27% after camera.width 640");
    EXPECT_TRUE(watch.poll(t0 + seconds(30), 0).empty()) << "once";
    ASSERT_EQ(watch.warnings().size(), 1U) << "it stands";
    const auto j = fima::web::toJson(watch.warnings()[0]);
    EXPECT_EQ(j["before_percent"], 100);
    EXPECT_EQ(j["after_percent"], 27);
    EXPECT_EQ(j["previous"]["camera.width"], 1280);
    // The engineer reverts: a new change replaces the warning.
    watch.changed(2, t0 + seconds(31), {{"camera.width", 640}}, {{"camera.width", 1280}});
    EXPECT_TRUE(watch.warnings().empty());
}

TEST(ReadRateWatch, ARateThatHeldRaisesNothing) {
    ReadRateWatch watch(1, seconds(10));
    const RateClock::time_point t0{};
    ReadCounts total;
    feed(watch, 1, t0, 0, 10, 1.0, 10, total);
    watch.changed(1, t0 + seconds(10), {{"camera.exposure_us", 2000}}, {{"camera.exposure_us", 1500}});
    feed(watch, 1, t0, 11, 20, 1.0, 10, total);
    EXPECT_TRUE(watch.poll(t0 + seconds(20), 0).empty());
    EXPECT_TRUE(watch.warnings().empty());
}

TEST(ReadRateWatch, ChangesInARowAreComparedWithTheRateBeforeTheFirst) {
    ReadRateWatch watch(1, seconds(10));
    const RateClock::time_point t0{};
    ReadCounts total;
    feed(watch, 1, t0, 0, 10, 0.2, 10, total);
    watch.changed(1, t0 + seconds(10), {{"camera.width", 1280}}, {{"camera.width", 640}});
    feed(watch, 1, t0, 11, 14, 0.2, 10, total);
    watch.changed(1, t0 + seconds(14), {{"camera.height", 720}}, {{"camera.height", 360}});
    feed(watch, 1, t0, 15, 24, 0.2, 10, total);
    const auto raised = watch.poll(t0 + seconds(24), 0);
    ASSERT_EQ(raised.size(), 1U);
    EXPECT_NEAR(raised[0].drop.before, 1.0, 1e-9) << "before the first change";
    EXPECT_EQ(raised[0].previous, (SettingMap{{"camera.height", 720}, {"camera.width", 1280}}));
    EXPECT_EQ(raised[0].changed, (SettingMap{{"camera.height", 360}, {"camera.width", 640}}));
}

TEST(ReadRateWatch, CameraKeysAreTheCamerasOwn) {
    EXPECT_EQ(fima::web::cameraKeys({{"camera.width", 640}, {"camera.device", "sim"}, {"log.level", "info"}}),
              (SettingMap{{"camera.width", 640}}));
}

TEST(EffectiveValues, OverridesAndPendingRestartSettings) {
    std::vector<fima::server::SettingState> listed;
    const auto add = [&](const char* key, const nlohmann::json& value) {
        const fima::server::SettingSpec* spec = fima::server::findSetting(key);
        ASSERT_NE(spec, nullptr) << key;
        listed.push_back({spec, value, false, 0, {}});
    };
    add("web.port", 8080);
    add("modbus.port", 1600);
    add("stream.port", 5020);
    add("camera.exposure_us", 1500);
    fima::web::RunningSettings running;
    running.started = {{"web.port", 28080}, {"modbus.port", 1502}, {"stream.port", 5020}, {"camera.exposure_us", 2000}};
    running.overrides = {{"web.port", "--web-port 28080 on the command line"}};
    const auto e = fima::web::effectiveValues(listed, running);
    ASSERT_EQ(e.size(), 2U) << "stream.port as stored; camera.exposure_us applied live";
    EXPECT_EQ(e.at("web.port").value, 28080);
    EXPECT_EQ(e.at("web.port").why, "--web-port 28080 on the command line");
    EXPECT_FALSE(e.at("web.port").pending);
    EXPECT_EQ(e.at("modbus.port").value, 1502);
    EXPECT_EQ(e.at("modbus.port").why, "waits for a restart");
    EXPECT_TRUE(e.at("modbus.port").pending);
}

} // namespace
