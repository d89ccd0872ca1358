#include "server/store/store.hpp"

#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <system_error>

#include "core/common/bounded_json.hpp"
#include "server/camera/camera_list.hpp"
#include "server/store/schema.hpp"
#include "server/store/store_internal.hpp"

namespace fima::server {
namespace {

using nlohmann::json;
using store_detail::nowMs;

std::string folderOf(const std::string& path) {
    const std::filesystem::path p(path);
    return p.has_parent_path() ? p.parent_path().string() : std::string(".");
}

// What the file system says before SQLite is asked, so that the common mistakes get a message
// that names them rather than SQLite's "unable to open database file".
Status checkAccess(const std::string& path, bool read_only) {
    std::error_code ec;
    const std::string folder = folderOf(path);
    if (!std::filesystem::is_directory(folder, ec)) {
        return ioError(path + ": cannot open the store: the folder " + folder +
                       " does not exist: create it (writable by the service user) or choose another path");
    }
    const bool exists = std::filesystem::exists(path, ec);
    if (read_only) {
        if (!exists) return ioError(path + ": cannot open the store read-only: the file does not exist");
        if (access(path.c_str(), R_OK) != 0) {
            return ioError(path + ": cannot read the store: " + std::system_category().message(errno) +
                           ": let the service user read it (chown/chmod)");
        }
        return Done{};
    }
    if (exists && access(path.c_str(), W_OK) != 0) {
        return ioError(path + ": the store file is read-only for this user (" + std::system_category().message(errno) +
                       "): make it writable by the service user (chown/chmod), or start the reader with "
                       "`fima serve --read-only-store` (settings then cannot be changed)");
    }
    if (access(folder.c_str(), W_OK | X_OK) != 0) {
        return ioError(path + ": the folder " + folder + " is not writable for this user (" +
                       std::system_category().message(errno) + "): the store creates " +
                       (exists ? "its -wal and -shm files" : "its file") +
                       " there: make the folder writable by the service user, or choose another path");
    }
    return Done{};
}

// The rows of a quick_check / integrity_check other than "ok", joined; empty when sound.
Expected<std::string> checkProblems(SqliteDatabase& db, const char* pragma) {
    auto check = db.prepare(pragma);
    if (!check) return check.error();
    std::string problems;
    auto rows = check->forEachRow([&](const SqliteStatement& row) {
        const std::string line = row.columnText(0);
        if (line != "ok") problems += (problems.empty() ? "" : "; ") + line;
    });
    if (!rows) return rows.error();
    return problems;
}

// `degraded`: the connection of a store whose disk is full (exclusive locking already set): its
// journal mode is left alone (WAL, which it reads with the index in memory).
Status configure(SqliteDatabase& db, const StoreOptions& options, bool degraded = false) {
    if (!options.read_only && !degraded) {
        auto mode = db.queryText("PRAGMA journal_mode = WAL");
        if (!mode) return mode.error();
        if (*mode != "wal") return db.failure("cannot switch the store to WAL mode (journal mode stays " + *mode + ")");
    }
    // FULL: a COMMIT returns once the WAL is synced, so a saved change survives power loss too.
    if (auto s = db.exec("PRAGMA synchronous = FULL; PRAGMA foreign_keys = ON"); !s) return s;
    if (options.max_pages > 0) {
        // PRAGMA takes no parameters; the number is the caller's option, formatted from an integer.
        if (auto s = db.exec("PRAGMA max_page_count = " + std::to_string(options.max_pages)); !s) return s;
    }
    auto problems = checkProblems(db, "PRAGMA quick_check(5)");
    if (!problems) return problems.error();
    if (!problems->empty()) {
        return db.failure("the store is damaged (quick_check: " + *problems +
                          "): move it aside and restore a backup, or let the reader create a new one with the "
                          "defaults");
    }
    return Done{};
}

// A store the disk cannot take writes for at open: SQLite could not make or size its -shm and
// -wal files (a full disk says SQLITE_FULL, or an I/O error sizing the -shm; a full directory,
// CANTOPEN).
bool unwritableAtOpen(SqliteFailure failure) {
    return failure == SqliteFailure::Full || failure == SqliteFailure::Io || failure == SqliteFailure::CantOpen;
}

// Read-write, never created, in exclusive locking mode set before the first access: SQLite then
// keeps the WAL index in heap memory and needs no -shm file (https://sqlite.org/wal.html, "Use of
// WAL without shared memory"). It reads the WAL too, so a store left by a crash reads whole.
Expected<SqliteDatabase> openDegraded(const std::string& path, SqliteDatabase::OpenOptions o,
                                      const StoreOptions& options) {
    o.read_only = false;
    o.create = false;
    o.immutable = false;
    auto db = SqliteDatabase::open(path, o);
    if (!db) return db.error();
    if (auto s = db->exec("PRAGMA locking_mode = EXCLUSIVE"); !s) return s.error();
    if (auto s = configure(*db, options, /*degraded=*/true); !s) return s.error();
    return db;
}

std::optional<std::uint64_t> freeBytesIn(const std::string& folder) {
    struct statvfs fs {};
    if (::statvfs(folder.c_str(), &fs) != 0) return std::nullopt;
    return static_cast<std::uint64_t>(fs.f_bavail) * fs.f_frsize;
}

std::string fullProblem(std::uint64_t free_bytes) {
    return "the disk holding the store is full (" + std::to_string(free_bytes / 1024) +
           " KiB free): the reader reads the store and refuses every change until there is room: free space";
}

const char* const kUnwritableProblem =
    "the store's files cannot be written (the system refused them at start-up): the reader reads the store and "
    "refuses every change until they can be: check the disk and the system log";
const char* const kGoneProblem =
    "the store file was removed or replaced under the running reader: restart the reader; until then every change "
    "is refused (it would be lost at the next start)";

} // namespace

const char* storeHealthName(StoreHealth health) {
    switch (health) {
    case StoreHealth::Ok:
        return "ok";
    case StoreHealth::ReadOnly:
        return "read_only";
    case StoreHealth::DiskFull:
        return "disk_full";
    case StoreHealth::Unwritable:
        return "unwritable";
    case StoreHealth::FileGone:
        return "file_gone";
    }
    return "ok";
}

Expected<std::unique_ptr<Store>> Store::open(const std::string& path, const StoreOptions& options) {
    if (auto s = checkAccess(path, options.read_only); !s) return s.error();
    std::error_code exists_ec;
    const bool existed = std::filesystem::exists(path, exists_ec);
    SqliteDatabase::OpenOptions o;
    o.read_only = options.read_only;
    o.busy_timeout_ms = options.busy_timeout_ms;
    auto db = SqliteDatabase::open(path, o);
    if (!db) return db.error();
    auto configured = configure(*db, options);
    if (!configured && options.read_only &&
        (db->lastFailure() == SqliteFailure::CantOpen || db->lastFailure() == SqliteFailure::ReadOnly)) {
        // A WAL store in a folder this user cannot write: its -shm file cannot be created (SQLite
        // says CANTOPEN, or READONLY_DIRECTORY when the file itself is writable). Read it as
        // immutable (no locks: a writer that starts meanwhile is not seen, which a reader of a
        // read-only medium, or a command that reads once, can accept).
        o.immutable = true;
        db = SqliteDatabase::open(path, o);
        if (!db) return db.error();
        configured = configure(*db, options);
    }
    StoreHealth degraded = StoreHealth::Ok;
    std::string degraded_problem;
    if (!configured && options.serve_when_unwritable && !options.read_only && existed &&
        unwritableAtOpen(db->lastFailure())) {
        *db = SqliteDatabase{}; // closed before the fallback takes its exclusive lock
        auto fallback = openDegraded(path, o, options);
        if (fallback) {
            db = std::move(fallback);
            configured = Done{};
            const auto free = freeBytesIn(folderOf(path));
            degraded = free && *free < kRoomToReopen ? StoreHealth::DiskFull : StoreHealth::Unwritable;
            degraded_problem = degraded == StoreHealth::DiskFull ? fullProblem(*free) : kUnwritableProblem;
        }
    }
    if (!configured) return configured.error();
    // Degraded: nothing is written, so a store that needs a migration is refused (it would need room).
    auto migrated = migrateSchema(*db, options.read_only || degraded != StoreHealth::Ok);
    if (!migrated) return migrated.error();
    struct stat file {};
    if (::stat(path.c_str(), &file) != 0) {
        return ioError(path + ": cannot open the store: the file went away while it was opened (" +
                       std::system_category().message(errno) + ")");
    }

    std::unique_ptr<Store> store(new Store());
    store->db_ = std::move(*db);
    store->path_ = path;
    store->options_ = options;
    store->read_only_ = options.read_only;
    store->opened_version_ = migrated->from_version;
    store->file_device_ = static_cast<std::uint64_t>(file.st_dev);
    store->file_inode_ = static_cast<std::uint64_t>(file.st_ino);
    store->degraded_ = degraded;
    store->degraded_problem_ = degraded_problem;
    store->setCondition(degraded, degraded_problem, false);
    store->installCommitGuard();
    return store;
}

StoreCondition Store::condition() const {
    const std::lock_guard lock(condition_mutex_);
    return condition_;
}

std::optional<std::uint64_t> Store::freeBytes() const { return freeBytesIn(folderOf(path_)); }

void Store::setCondition(StoreHealth degraded, std::string degraded_problem, bool gone) {
    StoreCondition c;
    if (gone) {
        c = {StoreHealth::FileGone, kGoneProblem};
    } else if (degraded != StoreHealth::Ok) {
        c = {degraded, std::move(degraded_problem)};
    } else if (read_only_) {
        c = {StoreHealth::ReadOnly, "the store is open read-only: every change is refused"};
    }
    const std::lock_guard lock(condition_mutex_);
    condition_ = std::move(c);
}

std::string Store::fileProblem() const {
    struct stat now {};
    if (::stat(path_.c_str(), &now) != 0) {
        // Gone (the file, or its folder); any other answer (a permission, an I/O error) is no
        // proof that the file changed, and the write finds out for itself.
        return errno == ENOENT || errno == ENOTDIR ? "removed" : "";
    }
    if (static_cast<std::uint64_t>(now.st_dev) != file_device_ || static_cast<std::uint64_t>(now.st_ino) != file_inode_)
        return "replaced";
    return "";
}

// Every commit of the connection asks first: a change that would go to a file the path no
// longer names is rolled back instead of acknowledged (it would be lost at the next start).
void Store::installCommitGuard() {
    db_.setCommitGuard([this]() -> std::string {
        if (read_only_ || fileProblem().empty()) return {};
        setCondition(degraded_, degraded_problem_, true); // mutex_ is held by the committing call
        return std::string("a change refused at its commit: ") + kGoneProblem + "; nothing of this change was saved";
    });
}

StoreCondition Store::recheck() {
    // Never waits behind a long call (an import, a backup): that call checks for itself.
    const std::unique_lock lock(mutex_, std::try_to_lock);
    if (!lock.owns_lock()) return condition();
    return recheckLocked();
}

StoreCondition Store::recheckLocked() {
    if (read_only_) return condition();
    const bool gone = !fileProblem().empty();
    if (gone && !gone_checkpointed_) {
        // The WAL's pages into the file opened (through the descriptors this connection holds)
        // and the WAL emptied: whatever the path names now, whoever opens it next does not read
        // this file's pages from its -wal. Best effort: a reader holding the WAL makes it busy.
        static_cast<void>(db_.exec("PRAGMA wal_checkpoint(TRUNCATE)"));
        gone_checkpointed_ = true;
    }
    if (!gone) gone_checkpointed_ = false;
    if (!gone && degraded_ != StoreHealth::Ok) {
        const auto free = freeBytes();
        const auto now = std::chrono::steady_clock::now();
        if (free && *free < kRoomToReopen) {
            degraded_ = StoreHealth::DiskFull;
            degraded_problem_ = fullProblem(*free);
        } else if (now - last_reopen_ >= std::chrono::seconds(1)) {
            last_reopen_ = now;
            reopenLocked();
        }
    }
    setCondition(degraded_, degraded_problem_, gone);
    return condition();
}

// From the degraded connection to a normal one, once the disk has room. The degraded one holds
// the file's exclusive lock, so it is closed first; if the normal open fails, it comes back.
void Store::reopenLocked() {
    db_ = SqliteDatabase{};
    SqliteDatabase::OpenOptions o;
    o.busy_timeout_ms = options_.busy_timeout_ms;
    o.create = false;
    auto fresh = SqliteDatabase::open(path_, o);
    Status ready = fresh ? configure(*fresh, options_) : Status(fresh.error());
    if (ready) {
        if (auto m = migrateSchema(*fresh, false); !m) ready = m.error();
    }
    if (ready && !fileProblem().empty()) ready = ioError(path_ + ": the file changed while it was opened again");
    if (ready) {
        db_ = std::move(*fresh);
        degraded_ = StoreHealth::Ok;
        degraded_problem_.clear();
        installCommitGuard();
        return;
    }
    if (fresh) *fresh = SqliteDatabase{};
    if (!fileProblem().empty()) return; // not the file it had: left closed (every call fails) until a restart
    auto back = openDegraded(path_, o, options_);
    if (!back) return; // left closed; the next recheck tries again
    db_ = std::move(*back);
    installCommitGuard();
}

Status Store::integrityCheck() const {
    const std::lock_guard lock(mutex_);
    auto problems = checkProblems(db_, "PRAGMA integrity_check(20)");
    if (!problems) return problems.error();
    if (!problems->empty()) return db_.failure("integrity_check: " + *problems);
    return Done{};
}

Status Store::refuseIfCannotWrite(std::string_view what) {
    if (read_only_) {
        return ioError(path_ + ": " + std::string(what) +
                       " refused: the store is open read-only (make the file and its folder writable by the service "
                       "user and restart the reader to change it)");
    }
    StoreCondition c;
    {
        const std::lock_guard lock(mutex_);
        c = recheckLocked(); // one stat; when degraded, a reopen if the disk has room again
    }
    if (c.health == StoreHealth::Ok) return Done{};
    return ioError(path_ + ": " + std::string(what) + " refused: " + c.problem + "; nothing of this change was saved");
}

// ---- settings ----

namespace {

// Cameras are numbered 1..kMaxCameras; the store holds a value of each camera's keys for each.
Status checkCamera(int camera) {
    if (camera < 1 || camera > kMaxCameras)
        return invalidArgument("camera " + std::to_string(camera) + ": cameras are numbered 1 to " +
                               std::to_string(kMaxCameras));
    return Done{};
}

// Where `spec`'s value for `camera` lives: camera 1's and the reader's keys in `settings`.
bool inCameraTable(const SettingSpec& spec, int camera) { return camera > 1 && spec.per_camera; }

} // namespace

Expected<json> Store::settingLocked(const SettingSpec& spec, int camera) const {
    auto st = inCameraTable(spec, camera)
                  ? db_.prepare("SELECT value FROM camera_settings WHERE camera = ? AND key = ?",
                                static_cast<std::int64_t>(camera), spec.key)
                  : db_.prepare("SELECT value FROM settings WHERE key = ?", spec.key);
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    if (!*row) return spec.default_value;
    const json stored = store_detail::parseStoredJson(st->columnText(0));
    auto valid = validateSetting(spec, stored);
    if (!valid) return spec.default_value;
    return std::move(*valid);
}

Expected<SettingMap> Store::settingsLocked(int camera) const {
    SettingMap values = defaultSettings();
    auto st = db_.prepare("SELECT key, value FROM settings");
    if (!st) return st.error();
    auto rows = st->forEachRow([&](const SqliteStatement& row) {
        const SettingSpec* spec = findSetting(row.columnText(0));
        if (spec == nullptr) return;              // a key this build does not know (written by another version)
        if (inCameraTable(*spec, camera)) return; // camera 1's: another camera has its own
        auto valid = validateSetting(*spec, store_detail::parseStoredJson(row.columnText(1)));
        if (valid) values[spec->key] = std::move(*valid);
    });
    if (!rows) return rows.error();
    if (camera == 1) return values;
    auto own =
        db_.prepare("SELECT key, value FROM camera_settings WHERE camera = ?", static_cast<std::int64_t>(camera));
    if (!own) return own.error();
    rows = own->forEachRow([&](const SqliteStatement& row) {
        const SettingSpec* spec = findSetting(row.columnText(0));
        if (spec == nullptr || !spec->per_camera) return;
        auto valid = validateSetting(*spec, store_detail::parseStoredJson(row.columnText(1)));
        if (valid) values[spec->key] = std::move(*valid);
    });
    if (!rows) return rows.error();
    return values;
}

Expected<json> Store::setting(std::string_view key, int camera) const {
    if (auto s = checkCamera(camera); !s) return s.error();
    const SettingSpec* spec = findSetting(key);
    if (spec == nullptr)
        return invalidArgument("unknown setting '" + std::string(key) + "' (docs/store.md lists them)");
    const std::lock_guard lock(mutex_);
    return settingLocked(*spec, camera);
}

Expected<SettingMap> Store::settings(int camera) const {
    if (auto s = checkCamera(camera); !s) return s.error();
    const std::lock_guard lock(mutex_);
    return settingsLocked(camera);
}

Expected<std::vector<SettingState>> Store::listSettings(int camera) const {
    if (auto s = checkCamera(camera); !s) return s.error();
    const std::lock_guard lock(mutex_);
    std::vector<SettingState> out;
    for (const SettingSpec& spec : settingSpecs())
        if (camera == 1 || spec.per_camera) out.push_back({&spec, spec.default_value, true, 0, {}});
    auto st = camera == 1 ? db_.prepare("SELECT key, value, updated_ms FROM settings")
                          : db_.prepare("SELECT key, value, updated_ms FROM camera_settings WHERE camera = ?",
                                        static_cast<std::int64_t>(camera));
    if (!st) return st.error();
    auto rows = st->forEachRow([&](const SqliteStatement& row) {
        const std::string key = row.columnText(0);
        for (SettingState& s : out) {
            if (s.spec->key != key) continue;
            auto valid = validateSetting(*s.spec, store_detail::parseStoredJson(row.columnText(1)));
            s.updated_ms = row.columnInt(2);
            if (valid) {
                s.value = std::move(*valid);
                s.is_default = false;
            } else {
                s.problem = "the stored value is not valid (" + valid.error().message + "); the default applies";
            }
        }
    });
    if (!rows) return rows.error();
    return out;
}

Status Store::setSetting(std::string_view key, const json& value, int camera) {
    SettingMap one;
    one.emplace(std::string(key), value);
    return setSettings(one, camera);
}

Status Store::writeSettingsLocked(const SettingMap& values, int camera) {
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    auto st = camera == 1
                  ? db_.prepare("INSERT INTO settings (key, value, updated_ms) VALUES (?, ?, ?) "
                                "ON CONFLICT (key) DO UPDATE SET value = excluded.value, "
                                "updated_ms = excluded.updated_ms")
                  : db_.prepare("INSERT INTO camera_settings (camera, key, value, updated_ms) VALUES (?, ?, ?, ?) "
                                "ON CONFLICT (camera, key) DO UPDATE SET value = excluded.value, "
                                "updated_ms = excluded.updated_ms");
    if (!st) return st.error();
    const std::int64_t now = nowMs();
    for (const auto& [key, value] : values) {
        st->reset();
        auto bound = camera == 1 ? st->bindAll(key, value.dump(), now)
                                 : st->bindAll(static_cast<std::int64_t>(camera), key, value.dump(), now);
        if (!bound) return bound;
        if (auto s = st->run(); !s) return s;
    }
    return tx->commit();
}

Status Store::setSettings(const SettingMap& values, int camera) {
    if (auto s = checkCamera(camera); !s) return s;
    if (auto s = refuseIfCannotWrite("changing settings"); !s) return s;
    SettingMap checked;
    for (const auto& [key, value] : values) {
        if (auto s = checkJsonLimits(value); !s) return invalidArgument(key + ": " + s.error().message);
        auto valid = validateSetting(key, value);
        if (!valid) return valid.error();
        if (camera > 1 && !findSetting(key)->per_camera)
            return invalidArgument(key + " is the reader's, the same for every camera: set it for camera 1");
        checked.emplace(key, std::move(*valid));
    }
    const std::lock_guard lock(mutex_);
    auto effective = settingsLocked(camera);
    if (!effective) return effective.error();
    for (const auto& [key, value] : checked)
        (*effective)[key] = value;
    if (auto s = validateSettings(*effective); !s) return s;
    return writeSettingsLocked(checked, camera);
}

Status Store::resetSetting(std::string_view key, int camera) {
    if (auto s = checkCamera(camera); !s) return s;
    if (auto s = refuseIfCannotWrite("resetting a setting"); !s) return s;
    const SettingSpec* spec = findSetting(key);
    if (spec == nullptr)
        return invalidArgument("unknown setting '" + std::string(key) + "' (docs/store.md lists them)");
    if (camera > 1 && !spec->per_camera)
        return invalidArgument(spec->key + " is the reader's, the same for every camera: reset it for camera 1");
    const std::lock_guard lock(mutex_);
    auto effective = settingsLocked(camera);
    if (!effective) return effective.error();
    (*effective)[spec->key] = spec->default_value;
    if (auto s = validateSettings(*effective); !s) return s;
    if (camera > 1)
        return db_.run("DELETE FROM camera_settings WHERE camera = ? AND key = ?", static_cast<std::int64_t>(camera),
                       spec->key);
    return db_.run("DELETE FROM settings WHERE key = ?", spec->key);
}

// ---- counters ----

Status Store::addToCounters(const std::map<std::string, std::uint64_t>& deltas) {
    if (auto s = refuseIfCannotWrite("saving counters"); !s) return s;
    for (const auto& [name, delta] : deltas) {
        const bool ok = !name.empty() && name.size() <= 64 &&
                        name.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_.") == std::string::npos;
        if (!ok) return invalidArgument("counter name '" + name + "': 1 to 64 of a-z, 0-9, '_' and '.'");
        if (delta > static_cast<std::uint64_t>(INT64_MAX))
            return invalidArgument("counter " + name + ": delta too large");
    }
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    auto st = db_.prepare("INSERT INTO counters (name, value, updated_ms) VALUES (?, ?, ?) "
                          "ON CONFLICT (name) DO UPDATE SET value = value + excluded.value, "
                          "updated_ms = excluded.updated_ms");
    if (!st) return st.error();
    const std::int64_t now = nowMs();
    for (const auto& [name, delta] : deltas) {
        st->reset();
        if (auto s = st->bindAll(name, static_cast<std::int64_t>(delta), now); !s) return s;
        if (auto s = st->run(); !s) return s;
    }
    return tx->commit();
}

Expected<std::map<std::string, std::uint64_t>> Store::counters() const {
    const std::lock_guard lock(mutex_);
    auto st = db_.prepare("SELECT name, value FROM counters ORDER BY name");
    if (!st) return st.error();
    std::map<std::string, std::uint64_t> out;
    auto rows = st->forEachRow(
        [&](const SqliteStatement& row) { out[row.columnText(0)] = static_cast<std::uint64_t>(row.columnInt(1)); });
    if (!rows) return rows.error();
    return out;
}

void CounterBatch::add(const std::string& name, std::uint64_t n) {
    const std::lock_guard lock(mutex_);
    pending_[name] += n;
}

Status CounterBatch::flush(Store& store) {
    std::map<std::string, std::uint64_t> batch;
    {
        const std::lock_guard lock(mutex_);
        batch.swap(pending_);
    }
    if (batch.empty()) return Done{};
    auto written = store.addToCounters(batch);
    if (!written) {
        const std::lock_guard lock(mutex_);
        for (const auto& [name, n] : batch)
            pending_[name] += n; // counted meanwhile + the batch that was not written
    }
    return written;
}

std::map<std::string, std::uint64_t> CounterBatch::pending() const {
    const std::lock_guard lock(mutex_);
    return pending_;
}

} // namespace fima::server
