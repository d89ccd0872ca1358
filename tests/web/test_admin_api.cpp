// The web API's parts for a plant engineer (docs/http-api.md): a station's edit and its files,
// the event log's range and keyset pages, roles, and the sessions listed and ended; each with
// what must be refused (bad ranges and cursors, another payload, unknown fields, the last admin,
// another user's session) and what must never be in an answer (session tokens, their hashes).
#include <gtest/gtest.h>

#include <thread>

#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"
#include "tests/web/web_api_rig.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/password_hash.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

using fima::server::EventLevel;
using fima::server::LogEvent;
using fima::server::Store;
using fima::server::testing::TempDir;
using fima::web::testing::Reply;
using fima::web::testing::WebClient;
using nlohmann::json;
namespace web = fima::web;
namespace http = boost::beast::http;

namespace {

using fima::web::testing::kPassword;

using fima::testing::contains;

class AdminApiTest : public fima::web::testing::WebApiRig {
  protected:
    AdminApiTest() { with_live_view_ = true; }

    // A client logged in as `user`, its browser named `agent`.
    WebClient login(const std::string& user, const std::string& password, const std::string& agent = "TestBrowser/1") {
        WebClient c = client();
        const Reply r =
            c.request(http::verb::post, "/api/auth/login", json{{"user", user}, {"password", password}}.dump(),
                      "application/json", {{"User-Agent", agent}});
        EXPECT_EQ(r.status, 200) << r.body;
        return c;
    }
    WebClient admin() { return login("admin", kPassword); }
    void addUser(const std::string& name, const std::string& role) {
        WebClient a = admin();
        ASSERT_EQ(a.post("/api/users", {{"user", name}, {"password", "viewer-pass"}, {"role", role}}).status, 201);
    }
};

std::vector<std::string> messages(const json& page) {
    std::vector<std::string> out;
    for (const auto& e : page["events"])
        out.push_back(e["message"].get<std::string>());
    return out;
}

} // namespace

TEST_F(AdminApiTest, AStationIsEditedButItsPayloadIsItsIdentity) {
    WebClient a = admin();
    ASSERT_EQ(a.post("/api/markers", {{"payload", "ST-7"}, {"name", "Bay 7"}, {"note", ""}}).status, 201);
    Reply r = a.put("/api/markers/ST-7", {{"name", "Press line 3, bay 7"}, {"note", "left of the door"}});
    ASSERT_EQ(r.status, 200) << r.body;
    auto list = a.get("/api/markers").json();
    ASSERT_EQ(list["markers"].size(), 1U);
    EXPECT_EQ(list["markers"][0]["name"], "Press line 3, bay 7");
    EXPECT_EQ(list["markers"][0]["note"], "left of the door");
    EXPECT_EQ(list["size_mm"], 50.0); // pattern.size_mm: what every station is printed at
    // Audited with what changed.
    auto audit = a.get("/api/events?source=web&q=changed%20marker").json();
    ASSERT_EQ(audit["events"].size(), 1U);
    EXPECT_TRUE(contains(audit["events"][0]["message"].get<std::string>(),
                         "name 'Bay 7' -> 'Press line 3, bay 7', note changed"))
        << audit["events"][0]["message"];

    r = a.put("/api/markers/ST-7", {{"payload", "ST-8"}, {"name", "x"}});
    EXPECT_EQ(r.status, 400);
    EXPECT_TRUE(contains(r.error(), "delete the station and add the new payload")) << r.error();
    EXPECT_EQ(a.put("/api/markers/ST-7", {{"payload", "ST-7"}, {"name", "same payload is fine"}}).status, 200);
    r = a.put("/api/markers/ST-7", {{"size_mm", 80}});
    EXPECT_EQ(r.status, 400);
    EXPECT_TRUE(contains(r.error(), "'size_mm': not a field")) << r.error();
    EXPECT_EQ(a.put("/api/markers/ST-7", json::array({1, 2})).status, 400);
    EXPECT_EQ(a.put("/api/markers/ST-7", {{"name", 5}}).status, 400);
    EXPECT_EQ(a.put("/api/markers/ST-7", {{"name", std::string(201, 'n')}}).status, 400);
    EXPECT_EQ(a.put("/api/markers/ST-7", {{"name", "line\nbreak"}}).status, 400);
    EXPECT_EQ(a.put("/api/markers/ST-9", {{"name", "unknown"}}).status, 404);
    EXPECT_EQ(a.get("/api/markers").json()["markers"][0]["name"], "same payload is fine");

    // A viewer reads and downloads, never edits.
    addUser("op", "viewer");
    WebClient v = login("op", "viewer-pass");
    EXPECT_EQ(v.put("/api/markers/ST-7", {{"name", "mine"}}).status, 403);
    r = v.get("/api/generate/marker?payload=ST-7&size_mm=50&format=svg");
    ASSERT_EQ(r.status, 200);
    EXPECT_TRUE(contains(r.body, "width=\"55.8824mm\"")) << r.body.substr(0, 200);
    EXPECT_EQ(v.get("/api/generate/marker?payload=ST-7&size_mm=50&format=pdf").status, 200);
    EXPECT_EQ(v.get("/print.html").status, 200);
    EXPECT_EQ(v.get("/print.js").status, 200);
}

TEST_F(AdminApiTest, EventPagesAreKeysetPagesOfTheRangeWithItsTotal) {
    std::vector<LogEvent> batch;
    for (int i = 0; i < 30; ++i) {
        LogEvent e;
        e.time_ms = 1'700'000'000'000 + std::int64_t{i / 2} * 1000; // two events a second: ties broken by id
        e.level = EventLevel::Info;
        e.source = "test";
        e.message = "event " + std::to_string(i);
        batch.push_back(e);
    }
    ASSERT_TRUE(store_->appendEvents(batch));
    WebClient a = admin();
    const std::string base = "/api/events?source=test&limit=10";
    json p1 = a.get(base).json();
    ASSERT_EQ(p1["events"].size(), 10U);
    EXPECT_EQ(p1["total"], 30);
    EXPECT_TRUE(p1["newer"].is_null());
    ASSERT_TRUE(p1["older"].is_string());
    EXPECT_EQ(messages(p1).front(), "event 29");

    // Events arriving meanwhile do not shift the next page.
    LogEvent late;
    late.time_ms = 1'800'000'000'000;
    late.source = "test";
    late.message = "late";
    ASSERT_TRUE(store_->appendEvent(late));
    json p2 = a.get(base + "&before=" + p1["older"].get<std::string>()).json();
    ASSERT_EQ(p2["events"].size(), 10U);
    EXPECT_EQ(messages(p2).front(), "event 19");
    EXPECT_EQ(p2["total"], 31);
    ASSERT_TRUE(p2["newer"].is_string());
    json p3 = a.get(base + "&before=" + p2["older"].get<std::string>()).json();
    EXPECT_EQ(messages(p3).front(), "event 9");
    EXPECT_EQ(messages(p3).back(), "event 0");
    EXPECT_TRUE(p3["older"].is_null());
    // Back up: the page newer than p3 is p2 again, newest first.
    json back = a.get(base + "&after=" + p3["newer"].get<std::string>()).json();
    EXPECT_EQ(messages(back), messages(p2));
    json top = a.get(base + "&after=" + p1["events"][0]["time_ms"].dump() + "." + p1["events"][0]["id"].dump()).json();
    EXPECT_EQ(messages(top), std::vector<std::string>{"late"});
    EXPECT_TRUE(top["newer"].is_null());

    // A range, inclusive at both ends.
    const std::string range = "/api/events?source=test&from_ms=1700000003000&to_ms=1700000004000";
    json in = a.get(range).json();
    EXPECT_EQ(in["total"], 4);
    EXPECT_EQ(messages(in), (std::vector<std::string>{"event 9", "event 8", "event 7", "event 6"}));
    // The export takes the same range.
    const Reply csv = a.get("/api/events/export?format=csv&source=test&from_ms=1700000003000&to_ms=1700000004000");
    ASSERT_EQ(csv.status, 200);
    EXPECT_TRUE(contains(csv.body, "event 6") && !contains(csv.body, "event 5") && !contains(csv.body, "event 10"));
}

TEST_F(AdminApiTest, HostileRangesAndCursorsAreRefusedInWords) {
    WebClient a = admin();
    const auto refused = [&](const std::string& query, const std::string& words) {
        const Reply r = a.get("/api/events?" + query);
        EXPECT_EQ(r.status, 400) << query << ": " << r.body;
        EXPECT_TRUE(contains(r.error(), words)) << query << ": " << r.error();
        EXPECT_FALSE(contains(r.body, "SELECT") || contains(r.body, dir_.file(""))) << r.body;
    };
    refused("from_ms=2000&to_ms=1000", "from <= to");
    refused("from_ms=-1", "from_ms: a time in ms since 1970");
    refused("to_ms=99999999999999999999", "to_ms: a time");
    refused("to_ms=253402300800000", "up to the year 9999");
    refused("from_ms=1e12", "from_ms");
    refused("before=abc", "before: a cursor");
    refused("before=1.", "before: a cursor");
    refused("before=.5", "before: a cursor");
    refused("after=1.0", "after: a cursor");
    refused("after=-5.3", "after: a cursor");
    refused("before=1.2.3", "before: a cursor");
    refused("before=1000.1%27%20OR%201=1", "before: a cursor");
    refused("before=" + std::string(60, '1') + ".1", "before: a cursor");
    refused("before=1.1&after=1.1", "one of them");
    refused("limit=0", "limit");
    refused("limit=100001", "limit");
    refused("q=" + std::string(201, 'x'), "q: at most 200 bytes");
    refused("level=loud", "level");
    EXPECT_EQ(a.get("/api/events?q=%25%27%22%5C").status, 200); // search text is text, not SQL
    EXPECT_EQ(a.get("/api/events?before=253402300799999.9223372036854775807").status, 200);
    EXPECT_EQ(a.get("/api/events/export?format=csv&from_ms=5&to_ms=1").status, 400);
}

TEST_F(AdminApiTest, RolesChangeAtOnceAndTheLastAdminStays) {
    addUser("op", "viewer");
    WebClient a = admin();
    WebClient v = login("op", "viewer-pass");
    EXPECT_EQ(v.get("/api/users").status, 403);
    EXPECT_EQ(v.put("/api/users/op/role", {{"role", "admin"}}).status, 403); // a viewer cannot promote itself

    Reply r = a.put("/api/users/op/role", {{"role", "admin"}});
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_EQ(r.json()["changed"], true);
    EXPECT_EQ(v.get("/api/users").status, 200); // the same session, admin from its next request
    r = a.put("/api/users/op/role", {{"role", "viewer"}});
    ASSERT_EQ(r.status, 200);
    EXPECT_EQ(v.get("/api/users").status, 403); // and no longer at once
    EXPECT_EQ(v.get("/api/auth/state").json()["role"], "viewer");

    r = a.put("/api/users/admin/role", {{"role", "viewer"}});
    EXPECT_EQ(r.status, 409);
    EXPECT_TRUE(contains(r.error(), "last admin")) << r.error();
    EXPECT_EQ(a.put("/api/users/op/role", {{"role", "root"}}).status, 400);
    EXPECT_EQ(a.put("/api/users/op/role", {{"role", 1}}).status, 400);
    EXPECT_EQ(a.put("/api/users/op/role", json::object()).status, 400);
    EXPECT_EQ(a.put("/api/users/nobody/role", {{"role", "admin"}}).status, 404);
    EXPECT_EQ(a.put("/api/users/" + std::string(300, 'x') + "/role", {{"role", "admin"}}).status, 404);
    EXPECT_EQ(a.put("/api/users/op/role", {{"role", "viewer"}}).json()["changed"], false);

    auto audit = a.get("/api/events?source=web&q=made%20%27op%27").json();
    ASSERT_EQ(audit["events"].size(), 2U);
    EXPECT_EQ(audit["events"][0]["message"], "'admin' made 'op' viewer (was admin)");
    EXPECT_EQ(audit["events"][1]["message"], "'admin' made 'op' admin (was viewer)");
}

TEST_F(AdminApiTest, SessionsAreListedWithoutTokensAndEndedByTheirOwnerOrAnAdmin) {
    addUser("op", "viewer");
    WebClient a = admin();
    WebClient v1 = login("op", "viewer-pass", "Plant PC <script>");
    WebClient v2 = login("op", "viewer-pass", "Tablet \xc3\xa9");
    WebClient other = login("admin", kPassword);

    Reply r = v1.get("/api/auth/sessions");
    ASSERT_EQ(r.status, 200);
    json mine = r.json()["sessions"];
    ASSERT_EQ(mine.size(), 2U);
    int current = 0;
    for (const auto& s : mine) {
        EXPECT_EQ(s["user"], "op");
        EXPECT_EQ(s["client"], "127.0.0.1");
        EXPECT_EQ(s["id"].get<std::string>().size(), 24U);
        EXPECT_FALSE(s.contains("token_hash") || s.contains("csrf_token"));
        EXPECT_GE(s["last_seen_ms"].get<std::int64_t>(), s["created_ms"].get<std::int64_t>());
        current += s["current"].get<bool>() ? 1 : 0;
    }
    EXPECT_EQ(current, 1);
    EXPECT_EQ(mine[0]["user_agent"], "Tablet ??");         // only printable ASCII kept
    EXPECT_EQ(mine[1]["user_agent"], "Plant PC <script>"); // text for the page to show as text
    // No token, no hash, no CSRF token in any answer.
    const std::string token = v1.cookie("fima_session");
    const Reply all = a.get("/api/sessions");
    ASSERT_EQ(all.status, 200);
    const json everyone = all.json()["sessions"];
    EXPECT_EQ(everyone.size(), 6U); // admin: setup, addUser's, a, other; op: two
    for (const Reply* reply : {static_cast<const Reply*>(&r), &all}) {
        EXPECT_FALSE(contains(reply->body, token));
        EXPECT_FALSE(contains(reply->body, web::sha256Hex(token)));
        EXPECT_FALSE(contains(reply->body, v1.cookie("fima_csrf")));
    }
    EXPECT_EQ(v1.get("/api/sessions").status, 403);
    EXPECT_EQ(a.get("/api/sessions?user=op").json()["sessions"].size(), 2U);

    // A viewer cannot end another user's session: it is answered as unknown.
    std::string admin_session;
    for (const auto& s : everyone)
        if (s["user"] == "admin" && !s["current"].get<bool>()) admin_session = s["id"];
    ASSERT_FALSE(admin_session.empty());
    EXPECT_EQ(v1.del("/api/sessions/" + admin_session).status, 404);
    EXPECT_EQ(v1.del("/api/sessions/nonsense").status, 404);
    EXPECT_EQ(v1.del("/api/sessions/" + std::string(500, 'a')).status, 404);

    // The admin ends v2's session: v2 is logged out at its next request.
    std::string v2_id;
    for (const auto& s : mine)
        if (!s["current"].get<bool>()) v2_id = s["id"];
    r = a.del("/api/sessions/" + v2_id);
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_EQ(r.json()["current"], false);
    EXPECT_EQ(v2.get("/api/markers").status, 401);
    EXPECT_EQ(v1.get("/api/markers").status, 200);
    EXPECT_EQ(a.del("/api/sessions/" + v2_id).status, 404);

    // "Log out my other sessions": the others of this user end, this one and other users' stay.
    WebClient v3 = login("op", "viewer-pass");
    r = v1.post("/api/auth/sessions/end-others", json::object());
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_EQ(r.json()["ended"], 1);
    EXPECT_EQ(v3.get("/api/markers").status, 401);
    EXPECT_EQ(v1.get("/api/markers").status, 200);
    EXPECT_EQ(other.get("/api/markers").status, 200);

    // A user ends their own current session: that is logging out.
    const std::string v1_id = v1.get("/api/auth/sessions").json()["sessions"][0]["id"];
    r = v1.del("/api/sessions/" + v1_id);
    ASSERT_EQ(r.status, 200);
    EXPECT_EQ(r.json()["current"], true);
    EXPECT_EQ(v1.get("/api/markers").status, 401);
    // Each end audited, naming whose and from where, never the token.
    const Reply audit = a.get("/api/events?source=web&q=ended");
    EXPECT_EQ(audit.json()["events"].size(), 3U) << audit.body;
    EXPECT_TRUE(contains(audit.body, "'admin' ended a session of 'op' logged in from 127.0.0.1")) << audit.body;
    EXPECT_FALSE(contains(audit.body, web::sha256Hex(token)));
}

TEST_F(AdminApiTest, ASessionsLastUseIsNotedOnceAMinuteAtMost) {
    WebClient a = admin();
    const auto seen = [&] {
        return a.get("/api/auth/sessions").json()["sessions"][0]["last_seen_ms"].get<std::int64_t>();
    };
    const std::int64_t first = seen();
    EXPECT_EQ(seen(), first); // requests within the minute write nothing
    // The store's record set a minute back: the next request notes its use.
    auto list = store_->sessions("admin", auth_->sessionNowMs());
    ASSERT_TRUE(list);
    for (const auto& s : *list) {
        fima::server::SessionRecord old = s;
        ASSERT_TRUE(store_->deleteSession(s.token_hash));
        old.created_ms -= 2 * web::Authenticator::kLastSeenResolution;
        ASSERT_TRUE(store_->addSession(old)); // last seen = created, two minutes ago
    }
    const std::int64_t before = auth_->sessionNowMs();
    a.get("/api/markers");
    EXPECT_GE(seen(), before);
}
