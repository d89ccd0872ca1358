// Opening the store: migrations from v1, and the files it must refuse or serve read-only.
#include <gtest/gtest.h>

#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <filesystem>
#include <functional>
#include <thread>

#include <sqlite3.h>

#include "server/store/schema.hpp"
#include "server/store/sqlite.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"

using fima::server::EventFilter;
using fima::server::EventLevel;
using fima::server::kSchemaVersion;
using fima::server::LogEvent;
using fima::server::SqliteDatabase;
using fima::server::SqliteFailure;
using fima::server::sqliteFailure;
using fima::server::Store;
using fima::server::StoreOptions;
using fima::server::testing::runInChild;
using fima::server::testing::runUnprivileged;
using fima::server::testing::sampleCalibration;
using fima::server::testing::TempDir;
using fima::server::testing::writeFile;
using nlohmann::json;

namespace {

SqliteDatabase::OpenOptions readOnly() {
    SqliteDatabase::OpenOptions o;
    o.read_only = true;
    return o;
}

StoreOptions readOnlyStore() {
    StoreOptions o;
    o.read_only = true;
    return o;
}

using fima::testing::contains;

// A file as the v1 code left it: the v1 SQL, user_version 1, and rows in every v1 table.
void createV1File(const std::string& path, const std::string& extra_sql = "") {
    auto db = SqliteDatabase::open(path, {});
    ASSERT_TRUE(db) << db.error().message;
    ASSERT_TRUE(db->exec("PRAGMA journal_mode = WAL"));
    ASSERT_TRUE(db->exec(fima::server::migrations()[0].sql));
    ASSERT_TRUE(db->exec("PRAGMA user_version = 1"));
    ASSERT_TRUE(db->run("INSERT INTO settings VALUES ('camera.fps', '30', 1000)"));
    ASSERT_TRUE(db->run("INSERT INTO settings VALUES ('light.mode', '\"on\"', 1000)"));
    ASSERT_TRUE(db->run("INSERT INTO markers VALUES ('ST-001', 'Bay 1', '', 5000)"));
    // v1 did not enforce one active calibration: two are active here.
    for (int i = 1; i <= 2; ++i) {
        ASSERT_TRUE(db->run("INSERT INTO calibrations (name, calibration, active, created_ms) VALUES (?, ?, 1, ?)",
                            "cal-" + std::to_string(i), sampleCalibration(900 + i).dump(), 1000 * i));
    }
    ASSERT_TRUE(db->run("INSERT INTO events (time_ms, level, source, message) VALUES (7000, 1, 'server', 'started')"));
    if (!extra_sql.empty()) { ASSERT_TRUE(db->exec(extra_sql)); }
}

std::int64_t userVersion(const std::string& path) {
    auto db = SqliteDatabase::open(path, readOnly());
    if (!db) return -1;
    auto v = db->queryInt("PRAGMA user_version");
    return v ? *v : -1;
}

} // namespace

TEST(StoreOpen, FreshFileGetsTheCurrentSchemaInWalMode) {
    TempDir dir;
    auto store = Store::open(dir.file("fima.db"));
    ASSERT_TRUE(store) << store.error().message;
    EXPECT_EQ((*store)->schemaVersionOpened(), 0);
    store->reset();
    EXPECT_EQ(userVersion(dir.file("fima.db")), kSchemaVersion);
    auto db = SqliteDatabase::open(dir.file("fima.db"), readOnly());
    ASSERT_TRUE(db);
    EXPECT_EQ(*db->queryText("PRAGMA journal_mode"), "wal");
}

TEST(StoreOpen, MigratesAVersion1File) {
    TempDir dir;
    const auto path = dir.file("v1.db");
    createV1File(path);
    ASSERT_EQ(userVersion(path), 1);

    auto store = Store::open(path);
    ASSERT_TRUE(store) << store.error().message;
    auto& s = **store;
    EXPECT_EQ(s.schemaVersionOpened(), 1);
    EXPECT_EQ(userVersion(path), kSchemaVersion);
    // v1's data is all there.
    EXPECT_EQ(*s.setting(fima::server::setting::kCameraFps), 30);
    EXPECT_EQ(*s.setting(fima::server::setting::kLightMode), "on");
    auto markers = s.markers();
    ASSERT_TRUE(markers);
    ASSERT_EQ(markers->size(), 1U);
    EXPECT_EQ((*markers)[0].name, "Bay 1");
    EXPECT_EQ((*markers)[0].updated_ms, 5000); // v2's new column, filled from created_ms
    // v2 keeps the newest of v1's two active calibrations active, and enforces one from now on.
    auto active = s.activeCalibration();
    ASSERT_TRUE(active && active->has_value());
    EXPECT_EQ((*active)->name, "cal-2");
    auto calibrations = s.calibrations();
    ASSERT_TRUE(calibrations);
    EXPECT_EQ(calibrations->size(), 2U);
    // v2's additions work: counters, and event data beside v1's events.
    ASSERT_TRUE(s.addToCounters({{"reads", 5}}));
    EXPECT_EQ(s.counters()->at("reads"), 5U);
    ASSERT_TRUE(s.appendEvent({0, 8000, EventLevel::Warning, "camera", "timeout", json{{"ms", 250}}}));
    auto events = s.events([] {
        EventFilter f;
        f.oldest_first = true;
        return f;
    }());
    ASSERT_TRUE(events);
    ASSERT_EQ(events->size(), 2U);
    EXPECT_EQ((*events)[0].message, "started");
    EXPECT_FALSE((*events)[0].data.has_value());
    EXPECT_EQ((*events)[1].data->at("ms"), 250);
    EXPECT_TRUE(s.integrityCheck());
}

TEST(StoreOpen, AFailedMigrationStepLeavesTheFileAtTheLastVersion) {
    TempDir dir;
    const auto path = dir.file("v1.db");
    // A table that v2 wants to create already exists (as a hand-edited file might have it).
    createV1File(path, "CREATE TABLE counters (x)");
    auto store = Store::open(path);
    ASSERT_FALSE(store.ok());
    EXPECT_TRUE(contains(store.error().message, "migration to schema v2")) << store.error().message;
    EXPECT_TRUE(contains(store.error().message, path)) << store.error().message;
    EXPECT_EQ(userVersion(path), 1);
    // The step was rolled back whole: events has no data column, the calibrations are as they were.
    auto db = SqliteDatabase::open(path, readOnly());
    ASSERT_TRUE(db);
    EXPECT_EQ(*db->queryInt("SELECT count(*) FROM pragma_table_info('events') WHERE name = 'data'"), 0);
    EXPECT_EQ(*db->queryInt("SELECT count(*) FROM calibrations WHERE active = 1"), 2);
}

TEST(StoreOpen, ANewerSchemaIsRefused) {
    TempDir dir;
    const auto path = dir.file("fima.db");
    ASSERT_TRUE(Store::open(path));
    {
        auto db = SqliteDatabase::open(path, {});
        ASSERT_TRUE(db);
        ASSERT_TRUE(db->exec("PRAGMA user_version = " + std::to_string(kSchemaVersion + 1)));
    }
    auto store = Store::open(path);
    ASSERT_FALSE(store.ok());
    EXPECT_TRUE(contains(store.error().message, "newer than this build")) << store.error().message;
    EXPECT_EQ(userVersion(path), kSchemaVersion + 1); // untouched
}

TEST(StoreOpen, AForeignDatabaseIsRefused) {
    TempDir dir;
    const auto path = dir.file("other.db");
    {
        auto db = SqliteDatabase::open(path, {});
        ASSERT_TRUE(db);
        ASSERT_TRUE(db->exec("CREATE TABLE orders (id INTEGER PRIMARY KEY)"));
    }
    auto store = Store::open(path);
    ASSERT_FALSE(store.ok());
    EXPECT_TRUE(contains(store.error().message, "not a FiMa store")) << store.error().message;
}

TEST(StoreOpen, AGarbageFileIsReportedAsCorrupt) {
    TempDir dir;
    const auto path = dir.file("fima.db");
    std::string garbage;
    for (int i = 0; i < 20000; ++i)
        garbage += static_cast<char>((i * 7919 + 13) % 251);
    writeFile(path, garbage);
    auto store = Store::open(path);
    ASSERT_FALSE(store.ok());
    const auto& m = store.error().message;
    EXPECT_TRUE(contains(m, path)) << m;
    EXPECT_TRUE(contains(m, "not a database")) << m;
    EXPECT_TRUE(contains(m, "restore a backup")) << m;
    EXPECT_EQ(fima::server::testing::readFile(path), garbage); // left as it was, for inspection
}

TEST(StoreOpen, ADamagedPageIsFoundAtOpen) {
    TempDir dir;
    const auto path = dir.file("fima.db");
    {
        auto store = Store::open(path);
        ASSERT_TRUE(store);
        std::vector<LogEvent> events;
        events.reserve(2000);
        for (int i = 0; i < 2000; ++i)
            events.push_back({0, i, EventLevel::Info, "test", "event number " + std::to_string(i), std::nullopt});
        ASSERT_TRUE((*store)->appendEvents(events));
    } // closing checkpoints the WAL into the file
    auto bytes = fima::server::testing::readFile(path);
    ASSERT_GT(bytes.size(), 40000U);
    for (std::size_t i = std::size_t{4096} * 3; i < std::size_t{4096} * 6;
         ++i) // pages 4-6: inside the events table or its index
        bytes[i] = static_cast<char>(0xA5);
    writeFile(path, bytes);
    auto store = Store::open(path);
    ASSERT_FALSE(store.ok());
    const auto& m = store.error().message;
    EXPECT_TRUE(contains(m, path)) << m;
    EXPECT_TRUE(contains(m, "damaged") || contains(m, "malformed")) << m;
}

TEST(StoreOpen, ReadOnlyFileAndFolderAreReportedAndServeReadsReadOnly) {
    TempDir dir;
    const auto path = dir.file("fima.db");
    {
        auto store = Store::open(path);
        ASSERT_TRUE(store);
        ASSERT_TRUE((*store)->setSetting("camera.fps", 25));
    }
    ASSERT_EQ(::chmod(dir.path().c_str(), 0777), 0);
    ASSERT_EQ(::chmod(path.c_str(), 0444), 0);

    // A read-only file opened read-write: refused at start-up, naming the file and the remedy.
    auto answer = runUnprivileged([&] {
        auto store = Store::open(path);
        return store ? std::string("opened") : store.error().message;
    });
    EXPECT_TRUE(contains(answer, path + ": the store file is read-only")) << answer;
    EXPECT_TRUE(contains(answer, "start the reader with `fima serve --read-only-store`")) << answer;

    // Opened read-only: reads work, every write is refused clearly.
    answer = runUnprivileged([&] {
        auto store = Store::open(path, readOnlyStore());
        if (!store) return "open: " + store.error().message;
        auto fps = (*store)->setting(fima::server::setting::kCameraFps);
        if (!fps || *fps != 25) return std::string("read failed");
        auto set = (*store)->setSetting("camera.fps", 30);
        if (set) return std::string("write accepted");
        auto fps_after = (*store)->setting(fima::server::setting::kCameraFps);
        return "refused: " + set.error().message + (fps_after && *fps_after == 25 ? " | value kept" : "");
    });
    EXPECT_TRUE(contains(answer, "refused: " + path + ": changing settings refused: the store is open read-only"))
        << answer;
    EXPECT_TRUE(contains(answer, "| value kept")) << answer;

    // The folder read-only too (a read-only medium): still readable.
    ASSERT_EQ(::chmod(dir.path().c_str(), 0555), 0);
    answer = runUnprivileged([&] {
        auto store = Store::open(path, readOnlyStore());
        if (!store) return "open: " + store.error().message;
        auto fps = (*store)->setting(fima::server::setting::kCameraFps);
        return fps && *fps == 25 ? std::string("read ok") : std::string("read failed");
    });
    EXPECT_EQ(answer, "read ok");
}

// A writable file in a folder this user cannot write (fima config get as another user than the
// service's, a store copied to a read-only share): SQLite cannot create the -shm file and says
// READONLY_DIRECTORY, not CANTOPEN; the read-only open must still serve reads.
TEST(StoreOpen, AWritableFileInAReadOnlyFolderServesReadsReadOnly) {
    TempDir dir;
    const auto folder = dir.file("ro");
    ASSERT_TRUE(std::filesystem::create_directory(folder));
    const auto path = folder + "/fima.db";
    {
        auto store = Store::open(path);
        ASSERT_TRUE(store);
        ASSERT_TRUE((*store)->setSetting("camera.fps", 25));
        ASSERT_TRUE((*store)->appendEvent({0, 1000, EventLevel::Info, "test", "kept", {}}));
    }
    ASSERT_EQ(::chmod(dir.path().c_str(), 0755), 0);
    ASSERT_EQ(::chmod(path.c_str(), 0666), 0);
    ASSERT_EQ(::chmod(folder.c_str(), 0555), 0);
    const auto answer = runUnprivileged([&] {
        auto store = Store::open(path, readOnlyStore());
        if (!store) return "open: " + store.error().message;
        auto fps = (*store)->setting(fima::server::setting::kCameraFps);
        auto events = (*store)->events(EventFilter{});
        if (!fps || *fps != 25 || !events || events->size() != 1) return std::string("read failed");
        auto set = (*store)->setSetting("camera.fps", 30);
        return set ? std::string("write accepted") : std::string("read ok, write refused");
    });
    ::chmod(folder.c_str(), 0755);
    if (answer == "cannot drop privileges") GTEST_SKIP() << "running as root and cannot become user nobody";
    EXPECT_EQ(answer, "read ok, write refused");
    EXPECT_FALSE(std::filesystem::exists(path + "-shm"));
}

TEST(StoreOpen, AnUnwritableFolderIsReported) {
    TempDir dir;
    const auto folder = dir.file("ro");
    ASSERT_TRUE(std::filesystem::create_directory(folder));
    ASSERT_EQ(::chmod(dir.path().c_str(), 0755), 0);
    ASSERT_EQ(::chmod(folder.c_str(), 0555), 0);
    const auto path = folder + "/fima.db";
    const auto answer = runUnprivileged([&] {
        auto store = Store::open(path);
        return store ? std::string("opened") : store.error().message;
    });
    EXPECT_TRUE(contains(answer, path + ": the folder " + folder + " is not writable")) << answer;
    EXPECT_FALSE(std::filesystem::exists(path));

    auto missing = Store::open(dir.file("no/such/folder/fima.db"));
    ASSERT_FALSE(missing.ok());
    EXPECT_TRUE(contains(missing.error().message, "does not exist")) << missing.error().message;
}

TEST(StoreOpen, AFullDiskRefusesChangesAndTheServiceGoesOn) {
    TempDir dir;
    const auto path = dir.file("fima.db");
    auto opened = Store::open(path, [] {
        StoreOptions o;
        o.max_pages = 40; // 160 KiB
        return o;
    }());
    ASSERT_TRUE(opened) << opened.error().message;
    auto& store = **opened;
    ASSERT_TRUE(store.setSetting("camera.fps", 25));
    const std::string text(500, 'x');
    fima::Status appended = fima::Done{};
    int batches = 0;
    while (appended && batches < 1000) {
        appended =
            store.appendEvents(std::vector<LogEvent>(20, LogEvent{0, batches, EventLevel::Info, "fill", text, {}}));
        ++batches;
    }
    ASSERT_FALSE(appended.ok()) << "the page limit was never reached";
    EXPECT_TRUE(contains(appended.error().message, "full")) << appended.error().message;

    // A change that needs room is refused whole, naming the file and the cause.
    std::string csv;
    for (int i = 0; i < 400; ++i)
        csv += "STATION-" + std::to_string(i) + ",Bay " + std::to_string(i) + "," + std::string(100, 'n') + "\n";
    auto imported = store.importMarkersCsv(csv);
    ASSERT_FALSE(imported.ok());
    EXPECT_TRUE(contains(imported.error().message, path)) << imported.error().message;
    EXPECT_TRUE(contains(imported.error().message, "nothing of this change was saved")) << imported.error().message;
    EXPECT_TRUE(store.markers()->empty());
    // Reads go on, and the last committed settings are there.
    EXPECT_EQ(*store.setting(fima::server::setting::kCameraFps), 25);
    EXPECT_TRUE(store.integrityCheck());
    // Making room lets changes through again.
    auto pruned = store.pruneEvents(1'000'000, 1, 10);
    ASSERT_TRUE(pruned) << pruned.error().message;
    EXPECT_TRUE(store.importMarkersCsv(csv));
    EXPECT_EQ(store.markers()->size(), 400U);
}

// A write the system refuses (EIO, EPERM of an immutable file, EROFS of a file system remounted
// read-only mid-run: SQLite's IOERR family) is told with what to check, like a full disk.
TEST(StoreOpen, AnIoErrorIsAFailureOfItsOwn) {
    EXPECT_EQ(sqliteFailure(SQLITE_IOERR_WRITE), SqliteFailure::Io);
    EXPECT_EQ(sqliteFailure(SQLITE_IOERR_FSYNC), SqliteFailure::Io);
    EXPECT_EQ(sqliteFailure(SQLITE_IOERR), SqliteFailure::Io);
    EXPECT_EQ(sqliteFailure(SQLITE_FULL), SqliteFailure::Full);
}

namespace {

StoreOptions servedWhenUnwritable() {
    StoreOptions o;
    o.serve_when_unwritable = true;
    return o;
}

fima::server::SessionRecord sessionOf(const std::string& user, const std::string& hash) {
    return {hash, user, "csrf-" + hash, 1000, 4'000'000'000'000};
}

} // namespace

// An existing store whose -shm file cannot be sized at open (here a file size limit below the
// 32 KiB it needs, as a full disk refuses it): refused by default; with serve_when_unwritable
// read with the WAL index in memory, every change refused with the reason, logins kept in memory,
// and opened normally again, by the next write, once the files can be written.
TEST(StoreOpen, AStoreWhoseFilesCannotBeWrittenAtOpenIsReadAndOpenedNormallyOnceTheyCan) {
    TempDir dir;
    const auto path = dir.file("fima.db");
    {
        auto store = Store::open(path);
        ASSERT_TRUE(store) << store.error().message;
        ASSERT_TRUE((*store)->setSetting("camera.fps", 25));
        ASSERT_TRUE((*store)->addMarker({"ST-001", "Bay 1", "", 0, 0}));
        ASSERT_TRUE((*store)->addUser({"admin", "pbkdf2-sha256$1$s$h", fima::server::UserRole::Admin, 0, 0}));
    }
    ASSERT_FALSE(std::filesystem::exists(path + "-shm")); // a clean close removes it
    const std::string answer = runInChild([&]() -> std::string {
        ::signal(SIGXFSZ, SIG_IGN); // a write past the limit fails with EFBIG instead
        rlimit limit{};
        ::getrlimit(RLIMIT_FSIZE, &limit);
        rlimit small = limit;
        small.rlim_cur = 16 * 1024;
        if (::setrlimit(RLIMIT_FSIZE, &small) != 0) return "setrlimit failed";
        auto refused = Store::open(path);
        if (refused) return "opened normally although the -shm cannot be sized";
        auto opened = Store::open(path, servedWhenUnwritable());
        if (!opened) return "degraded open: " + opened.error().message;
        Store& store = **opened;
        auto c = store.condition();
        if (c.health != fima::server::StoreHealth::Unwritable) return "condition " + c.problem;
        if (std::string(fima::server::storeHealthName(c.health)) != "unwritable") return "name";
        auto fps = store.setting(fima::server::setting::kCameraFps);
        if (!fps || *fps != 25) return "the stored setting is not read";
        if (!store.marker("ST-001") || !*store.marker("ST-001")) return "the marker is not read";
        auto set = store.setSetting("camera.fps", 30);
        if (set) return "a change was accepted";
        if (!contains(set.error().message, path + ": changing settings refused: the store's files cannot be written") ||
            !contains(set.error().message, "nothing of this change was saved"))
            return "refusal: " + set.error().message;
        // A login is no change: kept in memory, found, ended.
        if (!store.addSession(sessionOf("admin", "h1"))) return "a login was refused";
        auto found = store.session("h1", 2000);
        if (!found || !*found || (*found)->second != fima::server::UserRole::Admin) return "the login is not found";
        // Still unwritable: recheck tries to open it normally, fails, and reads on degraded.
        std::this_thread::sleep_for(std::chrono::milliseconds(1100));
        if (store.recheck().health != fima::server::StoreHealth::Unwritable) return "recheck: not unwritable";
        if (!store.setting(fima::server::setting::kCameraFps)) return "no read after a failed reopen";
        // The files can be written again: the next change (a second after the last try) opens it normally.
        if (::setrlimit(RLIMIT_FSIZE, &limit) != 0) return "setrlimit back failed";
        std::this_thread::sleep_for(std::chrono::milliseconds(1100));
        if (auto again = store.setSetting("camera.fps", 30); !again) return "after room: " + again.error().message;
        if (store.condition().health != fima::server::StoreHealth::Ok) return "not ok after the reopen";
        auto still = store.session("h1", 2000);
        if (!still || !*still) return "the login kept in memory was lost";
        return "ok";
    });
    EXPECT_EQ(answer, "ok");
    auto store = Store::open(path);
    ASSERT_TRUE(store) << store.error().message;
    EXPECT_EQ(*(*store)->setting(fima::server::setting::kCameraFps), 30);
    EXPECT_TRUE((*store)->integrityCheck());
}

// The commit guard turns a commit into a rollback and says why; nothing of it is saved.
TEST(StoreOpen, ACommitGuardThatRefusesRollsTheCommitBack) {
    TempDir dir;
    auto db = SqliteDatabase::open(dir.file("t.db"), {});
    ASSERT_TRUE(db) << db.error().message;
    ASSERT_TRUE(db->exec("PRAGMA journal_mode = WAL; CREATE TABLE t (x)"));
    std::string answer = "no";
    db->setCommitGuard([&] { return answer; });
    auto refused = db->run("INSERT INTO t VALUES (1)");
    ASSERT_FALSE(refused.ok());
    EXPECT_EQ(db->lastFailure(), SqliteFailure::Refused);
    EXPECT_EQ(refused.error().message, dir.file("t.db") + ": no");
    {
        auto tx = fima::server::SqliteTransaction::begin(*db);
        ASSERT_TRUE(tx);
        ASSERT_TRUE(db->run("INSERT INTO t VALUES (2)"));
        EXPECT_FALSE(tx->commit().ok());
    }
    EXPECT_EQ(*db->queryInt("SELECT count(*) FROM t"), 0);
    answer.clear();
    EXPECT_TRUE(db->run("INSERT INTO t VALUES (3)"));
    EXPECT_EQ(*db->queryInt("SELECT count(*) FROM t"), 1);
    SqliteDatabase closed;
    auto nothing = closed.prepare("SELECT 1");
    ASSERT_FALSE(nothing.ok());
    EXPECT_TRUE(contains(nothing.error().message, "closed")) << nothing.error().message;
}
