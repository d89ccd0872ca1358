// The store's web UI accounts and sessions (schema v3), and the migration that adds them.
#include <gtest/gtest.h>

#include "server/store/schema.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"

using fima::server::kSchemaVersion;
using fima::server::SqliteDatabase;
using fima::server::Store;
using fima::server::UserRecord;
using fima::server::UserRole;
using fima::server::testing::TempDir;

namespace {

UserRecord admin(const std::string& name = "admin") { return {name, "pbkdf2-sha256$1$c2FsdA$aGFzaA", UserRole::Admin}; }

using fima::server::testing::openTestStore;

} // namespace

TEST(StoreUsers, MigratesAVersion2FileAndKeepsItsData) {
    TempDir dir;
    const auto path = dir.file("v2.db");
    {
        auto db = SqliteDatabase::open(path, {});
        ASSERT_TRUE(db) << db.error().message;
        ASSERT_TRUE(db->exec(fima::server::migrations()[0].sql));
        ASSERT_TRUE(db->exec(fima::server::migrations()[1].sql));
        ASSERT_TRUE(db->exec("PRAGMA user_version = 2"));
        ASSERT_TRUE(db->run("INSERT INTO settings VALUES ('camera.exposure_us', '1500', 1000)"));
        ASSERT_TRUE(db->run("INSERT INTO markers VALUES ('ST-001', 'Bay 1', '', 5000, 5000)"));
    }
    auto store = Store::open(path);
    ASSERT_TRUE(store) << store.error().message;
    auto& s = **store;
    EXPECT_EQ(s.schemaVersionOpened(), 2);
    EXPECT_EQ(*s.setting(fima::server::setting::kCameraExposureUs), 1500);
    EXPECT_EQ(s.markers()->size(), 1U);
    EXPECT_EQ(*s.userCount(), 0);
    ASSERT_TRUE(s.addUser(admin()));
    EXPECT_EQ(*s.userCount(), 1);
    store->reset();
    auto db = SqliteDatabase::open(path, {});
    ASSERT_TRUE(db);
    EXPECT_EQ(*db->queryInt("PRAGMA user_version"), kSchemaVersion);
}

TEST(StoreUsers, TheFirstUserOnlyOnceAndNamesChecked) {
    TempDir dir;
    auto store = openTestStore(dir);
    ASSERT_TRUE(store);
    ASSERT_TRUE(store->addUser(admin(), true));
    auto second = store->addUser(admin("other"), true);
    ASSERT_FALSE(second.ok());
    EXPECT_NE(second.error().message.find("already set up"), std::string::npos);
    EXPECT_FALSE(store->addUser(admin()).ok()); // taken
    EXPECT_FALSE(store->addUser(admin("with space")).ok());
    EXPECT_FALSE(store->addUser(admin("")).ok());
    EXPECT_FALSE(store->addUser({"x", "", UserRole::Viewer}).ok());
    ASSERT_TRUE(store->addUser({"op", "h", UserRole::Viewer}));
    auto u = store->user("op");
    ASSERT_TRUE(u && u->has_value());
    EXPECT_EQ((*u)->role, UserRole::Viewer);
    EXPECT_EQ(store->users()->size(), 2U);
}

TEST(StoreUsers, SessionsExpireEndWithTheirUserAndWithAPasswordChange) {
    TempDir dir;
    auto store = openTestStore(dir);
    ASSERT_TRUE(store);
    ASSERT_TRUE(store->addUser(admin()));
    ASSERT_TRUE(store->addUser(admin("second")));
    ASSERT_TRUE(store->addSession({"t1", "admin", "c1", 1000, 2000}));
    ASSERT_TRUE(store->addSession({"t2", "second", "c2", 1000, 5000}));
    EXPECT_FALSE(store->addSession({"t3", "nobody", "c3", 1000, 5000}).ok());

    auto found = store->session("t1", 1500);
    ASSERT_TRUE(found && found->has_value());
    EXPECT_EQ((*found)->first.csrf_token, "c1");
    EXPECT_EQ((*found)->second, UserRole::Admin);
    EXPECT_FALSE(store->session("t1", 2000)->has_value()); // expired
    EXPECT_EQ(*store->pruneSessions(2000), 1);

    ASSERT_TRUE(store->setUserPassword("second", "new-hash"));
    EXPECT_FALSE(store->session("t2", 1500)->has_value()); // a new password ends the old sessions
    EXPECT_EQ((*store->user("second"))->password_hash, "new-hash");

    ASSERT_TRUE(store->addSession({"t4", "second", "c4", 1000, 5000}));
    ASSERT_TRUE(store->deleteUser("second"));
    EXPECT_FALSE(store->session("t4", 1500)->has_value());
    auto last = store->deleteUser("admin");
    ASSERT_FALSE(last.ok());
    EXPECT_NE(last.error().message.find("last admin"), std::string::npos);
}
