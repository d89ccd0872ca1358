// The store's session list (schema v5: ids, last use, origin), roles, and the event log's keyset
// pages and counts.
#include <gtest/gtest.h>

#include <set>

#include "server/store/schema.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"

using fima::server::EventCursor;
using fima::server::EventFilter;
using fima::server::EventLevel;
using fima::server::LogEvent;
using fima::server::SessionRecord;
using fima::server::SqliteDatabase;
using fima::server::Store;
using fima::server::UserRole;
using fima::server::testing::TempDir;

namespace {

constexpr const char* kHash = "pbkdf2-sha256$1$c2FsdA$aGFzaA";

using fima::server::testing::openTestStore;

SessionRecord session(const std::string& hash, const std::string& user, std::int64_t created) {
    SessionRecord s{hash, user, "csrf-" + hash, created, created + 3'600'000};
    s.client = "10.0.0.7";
    s.user_agent = "Mozilla/5.0 (X11)\n\x01 forged";
    return s;
}

LogEvent ev(std::int64_t time_ms, EventLevel level, const std::string& source, const std::string& message) {
    LogEvent e;
    e.time_ms = time_ms;
    e.level = level;
    e.source = source;
    e.message = message;
    return e;
}

} // namespace

TEST(StoreSessions, MigratesAVersion4FileGivingEachSessionAnIdAndItsLoginAsLastSeen) {
    TempDir dir;
    const auto path = dir.file("v4.db");
    {
        auto db = SqliteDatabase::open(path, {});
        ASSERT_TRUE(db) << db.error().message;
        for (int v = 0; v < 4; ++v)
            ASSERT_TRUE(db->exec(fima::server::migrations()[static_cast<std::size_t>(v)].sql));
        ASSERT_TRUE(db->exec("PRAGMA user_version = 4"));
        ASSERT_TRUE(db->run("INSERT INTO users VALUES ('op', ?, 'viewer', 1, 1)", kHash));
        ASSERT_TRUE(db->run("INSERT INTO sessions VALUES ('h1', 'op', 'c1', 1000, 9000000000000)"));
        ASSERT_TRUE(db->run("INSERT INTO sessions VALUES ('h2', 'op', 'c2', 2000, 9000000000000)"));
    }
    auto store = Store::open(path);
    ASSERT_TRUE(store) << store.error().message;
    EXPECT_EQ((*store)->schemaVersionOpened(), 4);
    auto list = (*store)->sessions("op", 5000);
    ASSERT_TRUE(list) << list.error().message;
    ASSERT_EQ(list->size(), 2U);
    EXPECT_EQ((*list)[0].token_hash, "h2"); // the newest login first
    EXPECT_EQ((*list)[0].last_seen_ms, 2000);
    EXPECT_EQ((*list)[1].last_seen_ms, 1000);
    EXPECT_EQ((*list)[0].id.size(), 24U);
    EXPECT_NE((*list)[0].id, (*list)[1].id);
    EXPECT_EQ((*list)[0].client, "");
    // The sessions from before still log in.
    auto found = (*store)->session("h1", 5000);
    ASSERT_TRUE(found && *found);
    EXPECT_EQ((*found)->first.user_name, "op");
    store->reset();
    auto db = SqliteDatabase::open(path, {});
    ASSERT_TRUE(db);
    EXPECT_EQ(*db->queryInt("PRAGMA user_version"), fima::server::kSchemaVersion);
}

TEST(StoreSessions, ListedWithTheirOriginEndedByIdAndTouched) {
    TempDir dir;
    auto store = openTestStore(dir);
    ASSERT_TRUE(store);
    ASSERT_TRUE(store->addUser({"admin", kHash, UserRole::Admin}));
    ASSERT_TRUE(store->addUser({"op", kHash, UserRole::Viewer}));
    ASSERT_TRUE(store->addSession(session("a1", "admin", 1000)));
    ASSERT_TRUE(store->addSession(session("o1", "op", 2000)));
    ASSERT_TRUE(store->addSession(session("o2", "op", 3000)));
    auto all = store->sessions("", 4000);
    ASSERT_TRUE(all);
    ASSERT_EQ(all->size(), 3U);
    std::set<std::string> ids;
    for (const auto& s : *all) {
        ids.insert(s.id);
        EXPECT_EQ(s.client, "10.0.0.7");
        EXPECT_EQ(s.user_agent, "Mozilla/5.0 (X11)?? forged"); // control characters cannot reach a page or log
        EXPECT_EQ(s.last_seen_ms, s.created_ms);
    }
    EXPECT_EQ(ids.size(), 3U);
    // Expired sessions are not listed.
    EXPECT_EQ(store->sessions("", 1000 + 3'600'000)->size(), 2U);

    ASSERT_TRUE(store->touchSession("o1", 50'000));
    ASSERT_TRUE(store->touchSession("o1", 40'000)); // never back
    EXPECT_EQ((*store->session("o1", 60'000))->first.last_seen_ms, 50'000);

    const std::string o1 = (*store->session("o1", 4000))->first.id;
    ASSERT_TRUE(store->deleteSessionById(o1));
    EXPECT_FALSE(*store->session("o1", 4000));
    EXPECT_FALSE(store->deleteSessionById(o1).ok());
    EXPECT_FALSE(store->deleteSessionById("").ok());
    EXPECT_FALSE(store->deleteSessionById("' OR 1=1 --").ok());
    EXPECT_EQ(store->sessions("", 4000)->size(), 2U);

    ASSERT_TRUE(store->addSession(session("o3", "op", 3500)));
    auto ended = store->deleteOtherSessions("op", "o3");
    ASSERT_TRUE(ended);
    EXPECT_EQ(*ended, 1); // o2
    EXPECT_TRUE(*store->session("o3", 4000));
    EXPECT_TRUE(*store->session("a1", 4000)); // another user's stays
}

TEST(StoreSessions, TheLastAdminKeepsTheRoleAndARoleChangeHoldsAtTheNextLookUp) {
    TempDir dir;
    auto store = openTestStore(dir);
    ASSERT_TRUE(store);
    ASSERT_TRUE(store->addUser({"admin", kHash, UserRole::Admin}));
    ASSERT_TRUE(store->addUser({"op", kHash, UserRole::Viewer}));
    ASSERT_TRUE(store->addSession(session("o1", "op", 1000)));
    auto demote = store->setUserRole("admin", UserRole::Viewer);
    ASSERT_FALSE(demote.ok());
    EXPECT_NE(demote.error().message.find("last admin"), std::string::npos) << demote.error().message;
    EXPECT_FALSE(store->setUserRole("nobody", UserRole::Admin).ok());

    ASSERT_TRUE(store->setUserRole("op", UserRole::Admin));
    EXPECT_EQ((*store->session("o1", 2000))->second, UserRole::Admin);
    ASSERT_TRUE(store->setUserRole("admin", UserRole::Viewer)); // op is an admin now
    ASSERT_FALSE(store->setUserRole("op", UserRole::Viewer).ok());
    ASSERT_TRUE(store->setUserRole("admin", UserRole::Admin));
    ASSERT_TRUE(store->setUserRole("op", UserRole::Viewer));
    EXPECT_EQ((*store->session("o1", 2000))->second, UserRole::Viewer);
}

TEST(StoreEventPages, KeysetPagesAreStableWhileEventsArriveAndTiesKeepTheirOrder) {
    TempDir dir;
    auto store = openTestStore(dir);
    ASSERT_TRUE(store);
    std::vector<LogEvent> batch;
    batch.reserve(25);
    for (int i = 0; i < 25; ++i) // three events at each time: the id breaks the tie
        batch.push_back(ev(1000 + (i / 3) * 10, i % 2 == 0 ? EventLevel::Info : EventLevel::Warning, "test",
                           "event " + std::to_string(i)));
    ASSERT_TRUE(store->appendEvents(batch));
    EventFilter f;
    f.limit = 10;
    auto first = store->events(f);
    ASSERT_TRUE(first);
    ASSERT_EQ(first->size(), 10U);
    EXPECT_EQ(first->front().message, "event 24");
    // New events after the first page was read move no event into or out of the next pages.
    ASSERT_TRUE(store->appendEvents({ev(5000, EventLevel::Info, "test", "late")}));
    std::vector<std::string> seen;
    for (const auto& e : *first)
        seen.push_back(e.message);
    f.before = EventCursor{first->back().time_ms, first->back().id};
    for (;;) {
        auto page = store->events(f);
        ASSERT_TRUE(page);
        if (page->empty()) break;
        for (const auto& e : *page)
            seen.push_back(e.message);
        f.before = EventCursor{page->back().time_ms, page->back().id};
    }
    ASSERT_EQ(seen.size(), 25U);
    for (int i = 0; i < 25; ++i)
        EXPECT_EQ(seen[static_cast<std::size_t>(i)], "event " + std::to_string(24 - i));
    // Newer than an event, oldest first: the ones just above it.
    EventFilter up;
    up.limit = 2;
    up.oldest_first = true;
    up.after = EventCursor{first->back().time_ms, first->back().id};
    auto above = store->events(up);
    ASSERT_TRUE(above);
    ASSERT_EQ(above->size(), 2U);
    EXPECT_EQ((*above)[0].message, "event 16");
    EXPECT_EQ((*above)[1].message, "event 17");
}

TEST(StoreEventPages, CountsAndTextSearchFollowTheFilter) {
    TempDir dir;
    auto store = openTestStore(dir);
    ASSERT_TRUE(store);
    ASSERT_TRUE(store->appendEvents({ev(100, EventLevel::Info, "camera", "Camera LOST"),
                                     ev(200, EventLevel::Warning, "modbus", "client gone"),
                                     ev(300, EventLevel::Error, "camera", "100% wrong_value"),
                                     ev(400, EventLevel::Info, "web", "'admin' logged in")}));
    EventFilter f;
    EXPECT_EQ(*store->countEvents(f), 4);
    f.from_ms = 200;
    f.to_ms = 300;
    EXPECT_EQ(*store->countEvents(f), 2);
    f.before = EventCursor{300, 1'000'000}; // cursors do not change the count
    EXPECT_EQ(*store->countEvents(f), 2);
    EventFilter text;
    text.text = "camera lost";
    EXPECT_EQ(*store->countEvents(text), 1);
    text.text = "CAMERA"; // the source too, case folded
    EXPECT_EQ(*store->countEvents(text), 2);
    text.text = "%"; // no pattern characters: the text as it is
    EXPECT_EQ(*store->countEvents(text), 1);
    text.text = "_";
    EXPECT_EQ(*store->countEvents(text), 1);
    text.text = "' OR 1=1 --";
    EXPECT_EQ(*store->countEvents(text), 0);
    EventFilter level;
    level.min_level = EventLevel::Warning;
    EXPECT_EQ(*store->countEvents(level), 2);
    auto e = store->events(level);
    ASSERT_TRUE(e);
    ASSERT_EQ(e->size(), 2U);
    EXPECT_EQ((*e)[0].time_ms, 300);
}
