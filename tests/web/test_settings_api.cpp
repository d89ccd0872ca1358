// The settings a plant engineer can trust (docs/http-api.md "Settings"), through a real socket:
// the value the service uses where it is not the stored one (a command-line override, a restart
// setting waiting), the restart list and POST /api/restart (admin, CSRF, audited), the warnings of
// a change that costs poses or reads (an image size other than the calibration's, modules under
// 2 px at the docking distance), and the read-rate watch's hooks. The service's side is played by the
// fixture's hooks: what it started with, what its command line says, a restart counted.
#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <thread>
#include <vector>

#include <boost/asio/executor_work_guard.hpp>

#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/web/web_api_rig.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

using fima::server::SettingMap;
using fima::server::Store;
using fima::server::testing::sampleCalibration;
using fima::server::testing::TempDir;
using fima::web::testing::Reply;
using fima::web::testing::WebClient;
using nlohmann::json;
namespace web = fima::web;

namespace {

constexpr const char* kPassword = "correct horse";

class SettingsApiTest : public fima::web::testing::WebApiRig {
  protected:
    SettingsApiTest() { admin_at_start_ = false; }
    void beforeApi() override {
        // As `fima serve --web-port 28080` started: the store's values, web.port the command line's.
        auto stored = store_->settings();
        ASSERT_TRUE(stored);
        started_ = *stored;
        started_["web.port"] = 28080;
    }
    void configure(web::WebBackend& b) override {
        if (!with_service_) return;
        b.service_settings.running = [this](int /*camera*/) -> std::optional<web::RunningSettings> {
            return web::RunningSettings{started_, {{"web.port", "--web-port 28080 on the command line"}}};
        };
        b.service_settings.restart = [this] { ++restarts_; };
        b.service_settings.watch_read_rate = [this](int camera, const SettingMap& previous, const SettingMap& changed) {
            const std::lock_guard lock(mutex_);
            watched_.push_back({camera, previous, changed});
        };
        b.service_settings.read_rate_warnings = [] {
            return json::array({{{"camera", 1}, {"text", "read rate fell from 100% to 27% after camera.width 640"}}});
        };
    }

    WebClient viewer() {
        WebClient a = admin();
        EXPECT_EQ(a.post("/api/users", {{"user", "op"}, {"password", "viewer-pass"}, {"role", "viewer"}}).status, 201);
        WebClient v = client();
        EXPECT_EQ(v.post("/api/auth/login", {{"user", "op"}, {"password", "viewer-pass"}}).status, 200);
        return v;
    }
    // The listing's entry of `key`.
    static json entry(const Reply& r, const std::string& key) {
        const json all = r.json(); // kept: the loop must not run over a temporary's member
        for (const auto& s : all["settings"])
            if (s["key"] == key) return s;
        return json();
    }

    struct Watched {
        int camera;
        SettingMap previous, changed;
    };

    bool with_service_ = true; // a derived fixture clears it before SetUp: a reader without the hooks
    SettingMap started_;
    std::atomic<int> restarts_{0};
    std::mutex mutex_;
    std::vector<Watched> watched_;
};

TEST_F(SettingsApiTest, ACommandLineOverrideShowsTheValueInEffectAndWhy) {
    WebClient a = admin();
    const Reply r = a.get("/api/settings");
    ASSERT_EQ(r.status, 200) << r.body;
    const json port = entry(r, "web.port");
    EXPECT_EQ(port["value"], 8080);
    EXPECT_EQ(port["effective"], 28080);
    EXPECT_EQ(port["effective_why"], "--web-port 28080 on the command line");
    EXPECT_EQ(port["pending"], false); // a restart keeps the command line's
    EXPECT_FALSE(entry(r, "modbus.port").contains("effective")) << "in effect as stored";
    // Stored the same as the command line's: nothing differs, nothing to say.
    ASSERT_EQ(a.put("/api/settings", {{"web.port", 28080}}).status, 200);
    EXPECT_FALSE(entry(a.get("/api/settings"), "web.port").contains("effective"));
    EXPECT_TRUE(a.get("/api/restart").json()["pending"].empty()) << "an override is not pending";
}

TEST_F(SettingsApiTest, AStoredRestartSettingIsPendingUntilTheServiceRunsIt) {
    WebClient a = admin();
    EXPECT_TRUE(a.get("/api/restart").json()["pending"].empty());
    ASSERT_EQ(a.put("/api/settings", {{"modbus.port", 1600}, {"camera.exposure_us", 1500}}).status, 200);
    const json pending = a.get("/api/restart").json()["pending"];
    ASSERT_EQ(pending.size(), 1U) << pending.dump() << ": a live setting is in effect at once";
    EXPECT_EQ(pending[0]["key"], "modbus.port");
    EXPECT_EQ(pending[0]["label"], "Modbus port");
    EXPECT_EQ(pending[0]["stored"], 1600);
    EXPECT_EQ(pending[0]["effective"], 1502);
    EXPECT_EQ(pending[0]["camera"], 1);
    const json port = entry(a.get("/api/settings"), "modbus.port");
    EXPECT_EQ(port["effective"], 1502);
    EXPECT_EQ(port["effective_why"], "waits for a restart");
    EXPECT_EQ(port["pending"], true);
    EXPECT_EQ(a.get("/api/restart").json()["can_restart"], true);
    // Stored back as the service runs it: nothing waits.
    ASSERT_EQ(a.put("/api/settings", {{"modbus.port", 1502}}).status, 200);
    EXPECT_TRUE(a.get("/api/restart").json()["pending"].empty());
    // After the restart the service runs the stored value: not pending either.
    ASSERT_EQ(a.put("/api/settings", {{"modbus.port", 1700}}).status, 200);
    started_["modbus.port"] = 1700;
    EXPECT_TRUE(a.get("/api/restart").json()["pending"].empty());
}

TEST_F(SettingsApiTest, RestartIsAnAdminsWithItsCsrfTokenAndAudited) {
    WebClient v = viewer();
    EXPECT_EQ(v.get("/api/restart").status, 200) << "a viewer reads what waits";
    EXPECT_EQ(v.post("/api/restart", json::object()).status, 403);
    WebClient a = admin();
    a.send_csrf = false;
    EXPECT_EQ(a.post("/api/restart", json::object()).status, 403);
    EXPECT_EQ(client().post("/api/restart", json::object()).status, 401);
    EXPECT_EQ(restarts_, 0);
    a.send_csrf = true;
    const Reply r = a.post("/api/restart", json::object());
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_EQ(r.json()["restarting"], true);
    EXPECT_EQ(restarts_, 1);
    fima::server::EventFilter f;
    f.text = "restarts the reader";
    auto events = store_->events(f);
    ASSERT_TRUE(events);
    ASSERT_EQ(events->size(), 1U);
    EXPECT_EQ(events->front().source, "web");
    EXPECT_NE(events->front().message.find("'admin'"), std::string::npos) << events->front().message;
}

TEST_F(SettingsApiTest, AnImageSizeOtherThanTheCalibrationsIsWarnedAboutAndStored) {
    WebClient a = admin();
    ASSERT_EQ(a.post("/api/calibrations", {{"name", "bench"}, {"calibration", sampleCalibration()}, {"activate", true}})
                  .status,
              201);
    const Reply small = a.put("/api/settings", {{"camera.width", 640}, {"camera.height", 360}});
    ASSERT_EQ(small.status, 200) << small.body;
    ASSERT_TRUE(small.json().contains("warnings")) << small.body;
    ASSERT_EQ(small.json()["warnings"].size(), 1U);
    const std::string w = small.json()["warnings"][0];
    EXPECT_NE(w.find("640x360 gives no pose"), std::string::npos) << w;
    EXPECT_NE(w.find("'bench' was made for 1280x720"), std::string::npos) << w;
    EXPECT_EQ(store_->get(fima::server::setting::kCameraWidth), 640) << "a warning, not a refusal";
    // What costs nothing says nothing: another setting, the calibration's own size again.
    EXPECT_FALSE(a.put("/api/settings", {{"camera.exposure_us", 1500}}).json().contains("warnings"));
    EXPECT_FALSE(a.put("/api/settings", {{"camera.width", 1280}, {"camera.height", 720}}).json().contains("warnings"));
}

TEST_F(SettingsApiTest, ASizeAtWhichTheRegisteredModulesAreUnder2PxAtTheDockingDistanceIsWarnedAbout) {
    WebClient a = admin();
    ASSERT_EQ(a.post("/api/markers", {{"payload", "ST-001"}}).status, 201);
    ASSERT_EQ(a.post("/api/calibrations", {{"name", "bench"}, {"calibration", sampleCalibration()}, {"activate", true}})
                  .status,
              201);
    // The robot docks with its base 400 mm in front of the pattern, the camera at the base's origin
    // looking ahead: the pattern 400 mm along the optical axis.
    const json geometry{{"camera", {{"position_mm", {0, 0, 0}}}}, {"target", {{"offset_mm", {0, 0, 400}}}}};
    ASSERT_EQ(a.put("/api/settings", {{"docking.geometry", geometry}}).status, 200);
    // 1280 px wide (fx 1000): the modules of ST-001's symbols on 50 mm are over 3 px; at 640 under 2.
    const Reply small = a.put("/api/settings", {{"camera.width", 640}, {"camera.height", 360}});
    ASSERT_EQ(small.status, 200) << small.body;
    const json warnings = small.json()["warnings"];
    ASSERT_EQ(warnings.size(), 2U) << small.body << ": the module and the calibration's size";
    const std::string w = warnings[0];
    EXPECT_NE(w.find("at 640x360 the registered patterns' Data Matrix modules"), std::string::npos) << w;
    EXPECT_NE(w.find("at the docking distance (400 mm): under 2 px"), std::string::npos) << w;
    // A larger pattern: the same size is fine for its modules (the calibration's warning stays).
    ASSERT_EQ(a.put("/api/settings", {{"camera.width", 1280}, {"camera.height", 720}}).status, 200);
    ASSERT_EQ(a.put("/api/settings", {{"pattern.size_mm", 200}}).status, 200);
    const Reply big = a.put("/api/settings", {{"camera.width", 640}, {"camera.height", 360}});
    ASSERT_EQ(big.json()["warnings"].size(), 1U) << big.body;
    EXPECT_NE(big.json()["warnings"][0].get<std::string>().find("gives no pose"), std::string::npos);
}

TEST_F(SettingsApiTest, WithoutACalibrationASizeChangeHasNoPoseWarning) {
    WebClient a = admin();
    const Reply r = a.put("/api/settings", {{"camera.width", 640}, {"camera.height", 360}});
    ASSERT_EQ(r.status, 200);
    EXPECT_FALSE(r.json().contains("warnings")) << r.body;
}

TEST_F(SettingsApiTest, ACameraChangeIsHandedToTheReadRateWatchWithThePreviousValues) {
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings", {{"camera.width", 640}, {"log.level", "debug"}}).status, 200);
    ASSERT_EQ(a.put("/api/settings", {{"log.level", "info"}}).status, 200); // no camera key: not watched
    ASSERT_EQ(a.put("/api/settings", {{"camera.width", 640}}).status, 200); // nothing changed: not watched
    const std::lock_guard lock(mutex_);
    ASSERT_EQ(watched_.size(), 1U);
    EXPECT_EQ(watched_[0].camera, 1);
    EXPECT_EQ(watched_[0].previous, (SettingMap{{"camera.width", 1280}}));
    EXPECT_EQ(watched_[0].changed, (SettingMap{{"camera.width", 640}})) << "the camera keys only";
    const Reply r = a.get("/api/read-rate");
    ASSERT_EQ(r.status, 200);
    ASSERT_EQ(r.json()["warnings"].size(), 1U);
    EXPECT_EQ(r.json()["warnings"][0]["camera"], 1);
}

class SettingsApiWithoutServiceTest : public SettingsApiTest {
  protected:
    void SetUp() override {
        with_service_ = false;
        SettingsApiTest::SetUp();
    }
};

TEST_F(SettingsApiWithoutServiceTest, NoHooksNoEffectiveValuesAndNoRestart) {
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings", {{"modbus.port", 1600}}).status, 200);
    EXPECT_FALSE(entry(a.get("/api/settings"), "modbus.port").contains("effective"));
    const json restart = a.get("/api/restart").json();
    EXPECT_TRUE(restart["pending"].empty());
    EXPECT_EQ(restart["can_restart"], false);
    const Reply r = a.post("/api/restart", json::object());
    EXPECT_EQ(r.status, 503);
    EXPECT_NE(r.error().find("cannot restart itself"), std::string::npos) << r.body;
    EXPECT_TRUE(a.get("/api/read-rate").json()["warnings"].empty());
}

} // namespace
