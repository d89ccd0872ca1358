// GET /metrics through a real socket (web/api/metrics.hpp, docs/http-api.md "Metrics"): the text
// format's content type without a session, the bearer token (missing, malformed, wrong, right),
// off (404), no query string, no other method, the token changed live by an admin without the
// service seeing it, a scrape that is no login (no back-off, no login event) and a refused one
// logged once without the token, and a failing source answered in fixed words.
#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <string>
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
using fima::server::testing::TempDir;
using fima::web::testing::Reply;
using fima::web::testing::WebClient;
using nlohmann::json;
namespace web = fima::web;
namespace http = boost::beast::http;

namespace {

using fima::web::testing::kPassword;
constexpr const char* kToken = "s3cr3t-Metrics.Token_0123";

class MetricsApiTest : public fima::web::testing::WebApiRig {
  protected:
    MetricsApiTest() { admin_at_start_ = false; }
    void beforeApi() override {
        if (!stored_token_.empty()) { ASSERT_TRUE(store_->setSetting("metrics.token", stored_token_)); }
    }
    void configure(web::WebBackend& b) override {
        b.stream = "camera1";
        b.apply_settings = [this](int /*camera*/, const SettingMap& changed) {
            const std::lock_guard lock(mutex_);
            for (const auto& [key, value] : changed)
                applied_.push_back(key);
        };
        b.log_event = [this](fima::server::EventLevel /*level*/, const std::string& source, const std::string& text) {
            const std::lock_guard lock(mutex_);
            log_.push_back(source + ": " + text);
        };
        b.metrics = [this]() -> fima::Expected<web::ReaderMetrics> {
            if (fail_) return fima::invalidArgument("status of camera 1 has no boolean 'fault'");
            web::ReaderMetrics m;
            m.version = "test";
            web::CameraMetrics& c = m.cameras.emplace_back();
            c.name = "camera1";
            c.stream.reads = 42;
            c.results = web::ResultMetrics().snapshot();
            return m;
        };
    }

    Reply scrape(const std::map<std::string, std::string>& headers = {}, const std::string& target = "/metrics") {
        return client().request(http::verb::get, target, "", "", headers);
    }
    std::vector<std::string> log() {
        const std::lock_guard lock(mutex_);
        return log_;
    }

    std::string stored_token_; // a derived fixture's: stored before the API reads it
    std::atomic<bool> fail_{false};
    std::mutex mutex_;
    std::vector<std::string> applied_; // keys the service was handed
    std::vector<std::string> log_;
};

class MetricsTokenTest : public MetricsApiTest {
  protected:
    void SetUp() override {
        stored_token_ = kToken;
        MetricsApiTest::SetUp();
    }
};

} // namespace

TEST_F(MetricsApiTest, ServesTheTextFormatWithoutASession) {
    const Reply r = scrape();
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_EQ(r.message[http::field::content_type], "text/plain; version=0.0.4; charset=utf-8");
    EXPECT_EQ(r.message[http::field::cache_control], "no-store");
    EXPECT_NE(r.body.find("# TYPE fima_reads_total counter\n"), std::string::npos) << r.body;
    EXPECT_NE(r.body.find("fima_reads_total{camera=\"1\",camera_name=\"camera1\"} 42\n"), std::string::npos) << r.body;
    // Another method: 405; a query string: 400, nothing rendered.
    EXPECT_EQ(client().request(http::verb::post, "/metrics", "{}").status, 405);
    const Reply q = scrape({}, "/metrics?camera=1");
    EXPECT_EQ(q.status, 400);
    EXPECT_EQ(q.error(), "/metrics takes no query parameters");
}

TEST_F(MetricsApiTest, OffIsNotFound) {
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings", {{"metrics.enabled", false}}).status, 200);
    const Reply r = scrape();
    EXPECT_EQ(r.status, 404);
    EXPECT_EQ(r.error(), "metrics are off on this reader (metrics.enabled)");
    ASSERT_EQ(a.put("/api/settings", {{"metrics.enabled", true}}).status, 200);
    EXPECT_EQ(scrape().status, 200);
}

TEST_F(MetricsTokenTest, ABearerTokenIsRequiredAndComparedWhole) {
    Reply r = scrape();
    EXPECT_EQ(r.status, 401);
    EXPECT_EQ(r.message[http::field::www_authenticate], "Bearer realm=\"fima-reader metrics\"");
    EXPECT_EQ(r.error(), "a bearer token is required (Authorization: Bearer <metrics.token>)");
    EXPECT_EQ(r.body.find("fima_"), std::string::npos);
    for (const std::string& bad :
         {std::string("Bearer wrong-token-0123456789"), std::string("Bearer ") + kToken + "x",
          std::string("Bearer ") + std::string(kToken).substr(1), std::string("Basic ") + kToken, std::string(kToken),
          std::string("Bearer"), "Bearer " + std::string(4000, 'a')}) {
        r = scrape({{"Authorization", bad}});
        EXPECT_EQ(r.status, 401) << bad;
        EXPECT_EQ(r.message[http::field::www_authenticate],
                  "Bearer realm=\"fima-reader metrics\", error=\"invalid_token\"")
            << bad;
        EXPECT_EQ(r.body.find(kToken), std::string::npos) << "the answer never shows the token";
    }
    EXPECT_EQ(scrape({{"Authorization", std::string("Bearer ") + kToken}}).status, 200);
    EXPECT_EQ(scrape({{"Authorization", std::string("bearer  ") + kToken + " "}}).status, 200); // scheme in any case
}

// A scraper with a wrong token is no login: the login back-off never starts, the admin logs in
// from the same address at once; the refusals are logged once (a minute), without the token.
TEST_F(MetricsTokenTest, ARefusedScrapeIsNoLoginAndIsLoggedOnce) {
    for (int i = 0; i < 10; ++i)
        EXPECT_EQ(scrape({{"Authorization", "Bearer wrong-token-0123456789"}}).status, 401);
    WebClient a = admin(); // setup, then a login: neither 429
    EXPECT_EQ(a.post("/api/auth/login", {{"user", "admin"}, {"password", kPassword}}).status, 200);
    int refused = 0;
    for (const auto& line : log()) {
        EXPECT_EQ(line.find("wrong-token"), std::string::npos) << line;
        EXPECT_EQ(line.find(kToken), std::string::npos) << line;
        if (line.find("refused a metrics scrape from 127.0.0.1: a wrong token") != std::string::npos) ++refused;
    }
    EXPECT_EQ(refused, 1);
}

// An admin sets the token live: the next scrape needs it; the service is never handed the
// metrics keys (its log of live settings would show the token).
TEST_F(MetricsApiTest, TheTokenAppliesLiveAndNeverReachesTheService) {
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings", {{"metrics.token", kToken}, {"light.mode", "on"}}).status, 200);
    EXPECT_EQ(scrape().status, 401);
    EXPECT_EQ(scrape({{"Authorization", std::string("Bearer ") + kToken}}).status, 200);
    {
        const std::lock_guard lock(mutex_);
        EXPECT_EQ(applied_, std::vector<std::string>{"light.mode"});
    }
    // A token breaking the rule is refused, the old one stays.
    const Reply bad = a.put("/api/settings", {{"metrics.token", "short"}});
    EXPECT_EQ(bad.status, 400);
    EXPECT_NE(bad.error().find("16 to 128 letters"), std::string::npos) << bad.error();
    EXPECT_EQ(scrape({{"Authorization", std::string("Bearer ") + kToken}}).status, 200);
    ASSERT_EQ(a.del("/api/settings/metrics.token").status, 200);
    EXPECT_EQ(scrape().status, 200);
}

// The token is a credential: the settings API says whether it is set, never what it is (to an
// admin neither: a viewer reads the same list, and a screenshot of the page must not carry it).
TEST_F(MetricsApiTest, TheSettingsApiNeverShowsTheToken) {
    WebClient a = admin();
    const auto token_row = [&a] {
        const Reply r = a.get("/api/settings");
        EXPECT_EQ(r.status, 200);
        const nlohmann::json list = r.json();
        for (const auto& s : list["settings"])
            if (s["key"] == "metrics.token") return nlohmann::json(s);
        return nlohmann::json();
    };
    EXPECT_EQ(token_row()["is_set"], false);
    ASSERT_EQ(a.put("/api/settings", {{"metrics.token", kToken}}).status, 200);
    const nlohmann::json row = token_row();
    EXPECT_EQ(row["secret"], true);
    EXPECT_EQ(row["is_set"], true);
    EXPECT_EQ(row["value"], "");
    EXPECT_FALSE(row.contains("effective"));
    EXPECT_EQ(a.get("/api/settings").body.find(kToken), std::string::npos);
    EXPECT_EQ(a.get("/api/restart").body.find(kToken), std::string::npos);
}

TEST_F(MetricsApiTest, ASourceThatFailsIsAnInternalErrorInFixedWords) {
    fail_ = true;
    const Reply r = scrape();
    EXPECT_EQ(r.status, 500);
    EXPECT_EQ(r.error(), "internal error; see the event log");
    bool logged = false;
    for (const auto& line : log())
        logged = logged || line.find("metrics: status of camera 1 has no boolean 'fault'") != std::string::npos;
    EXPECT_TRUE(logged);
}
