// The web API while the fleet manages the registry (fleet.registry_topic set, docs/fleet.md "Fleet
// registry"): every change of the registry answers 409 naming the topic and the version held, the
// list says whose it is, and the registry is the reader's own again once the topic is cleared.
#include <gtest/gtest.h>

#include <thread>

#include "server/fleet/fleet_registry.hpp"
#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/web/web_api_rig.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

using fima::server::Store;
using fima::server::testing::TempDir;
using fima::web::testing::Reply;
using fima::web::testing::WebClient;
using nlohmann::json;
namespace web = fima::web;
namespace http = boost::beast::http;

namespace {

using fima::web::testing::kPassword;

class FleetRegistryApiTest : public fima::web::testing::WebApiRig {
  protected:
    FleetRegistryApiTest() { with_live_view_ = true; }
};

} // namespace

TEST_F(FleetRegistryApiTest, WhileTheFleetManagesTheRegistryEveryChangeIsRefusedWith409) {
    WebClient a = admin();
    ASSERT_EQ(a.post("/api/markers", {{"payload", "LOCAL-1"}, {"name", "mine"}}).status, 201);
    EXPECT_TRUE(a.get("/api/markers").json()["fleet"].is_null()) << "the reader's own registry";
    ASSERT_EQ(a.put("/api/settings", {{"fleet.registry_topic", "plant/fleet/registry"}}).status, 200);

    // Before any document: the topic, and no version yet.
    Reply r = a.post("/api/markers", {{"payload", "ST-9"}});
    EXPECT_EQ(r.status, 409);
    EXPECT_EQ(r.json()["error"], "the marker registry is managed by the fleet (topic plant/fleet/registry, no "
                                 "version applied yet): edit the fleet's list");

    fima::fleet::FleetRegistrySync sync(*store_, "mqtt topic plant/fleet/registry");
    sync.onDocument(json{{"version", "2024-05-01.2"},
                         {"markers", {{{"payload", "ST-1"}, {"name", "Bay 1"}}, {{"payload", "ST-2"}}}}}
                        .dump());
    const std::string message = "the marker registry is managed by the fleet (topic plant/fleet/registry, version "
                                "2024-05-01.2): edit the fleet's list";
    r = a.post("/api/markers", {{"payload", "ST-9"}});
    EXPECT_EQ(r.status, 409);
    EXPECT_EQ(r.json()["error"], message);
    r = a.put("/api/markers/ST-1", {{"name", "renamed here"}});
    EXPECT_EQ(r.status, 409);
    EXPECT_EQ(r.json()["error"], message);
    r = a.del("/api/markers/ST-1");
    EXPECT_EQ(r.status, 409);
    EXPECT_EQ(r.json()["error"], message);
    r = a.request(http::verb::post, "/api/markers/import", "ST-10,Bay 10\n", "text/csv");
    EXPECT_EQ(r.status, 409);
    EXPECT_EQ(r.json()["error"], message);

    // Reading still works, and says whose list it is.
    const json list = a.get("/api/markers").json();
    ASSERT_EQ(list["markers"].size(), 2U);
    EXPECT_EQ(list["markers"][0]["name"], "Bay 1");
    EXPECT_EQ(list["fleet"]["topic"], "plant/fleet/registry");
    EXPECT_EQ(list["fleet"]["version"], "2024-05-01.2");
    EXPECT_EQ(list["fleet"]["message"], message);
    EXPECT_TRUE(list["fleet"]["applied_at"].get<std::string>().ends_with("Z"));

    // Cleared: the reader's own again, the fleet's stations kept as they were.
    ASSERT_EQ(a.put("/api/settings", {{"fleet.registry_topic", ""}}).status, 200);
    EXPECT_EQ(a.post("/api/markers", {{"payload", "ST-9"}}).status, 201);
    EXPECT_EQ(a.del("/api/markers/ST-1").status, 200);
    EXPECT_TRUE(a.get("/api/markers").json()["fleet"].is_null());
}

TEST_F(FleetRegistryApiTest, TheTopicSettingTakesOneTopicOnly) {
    WebClient a = admin();
    for (const char* bad : {"plant/+/registry", "plant/#", "$SYS/broker"}) {
        const Reply r = a.put("/api/settings", {{"fleet.registry_topic", bad}});
        EXPECT_EQ(r.status, 400) << bad << ": " << r.body;
    }
    EXPECT_EQ(a.put("/api/settings", {{"fleet.registry_topic", std::string(201, 't')}}).status, 400);
    EXPECT_EQ(a.put("/api/settings", {{"fleet.registry_topic", "fima/fleet/registry"}}).status, 200);
}
