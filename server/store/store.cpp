#include "server/store/store.hpp"

#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <system_error>

#include "core/common/bounded_json.hpp"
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
                       "): make it writable by the service user (chown/chmod), or start the reader with the store "
                       "read-only (settings then cannot be changed)");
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

Status configure(SqliteDatabase& db, const StoreOptions& options) {
    if (!options.read_only) {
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

} // namespace

Expected<std::unique_ptr<Store>> Store::open(const std::string& path, const StoreOptions& options) {
    if (auto s = checkAccess(path, options.read_only); !s) return s.error();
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
    if (!configured) return configured.error();
    auto migrated = migrateSchema(*db, options.read_only);
    if (!migrated) return migrated.error();

    std::unique_ptr<Store> store(new Store());
    store->db_ = std::move(*db);
    store->path_ = path;
    store->read_only_ = options.read_only;
    store->opened_version_ = migrated->from_version;
    return store;
}

Status Store::integrityCheck() const {
    const std::lock_guard lock(mutex_);
    auto problems = checkProblems(db_, "PRAGMA integrity_check(20)");
    if (!problems) return problems.error();
    if (!problems->empty()) return db_.failure("integrity_check: " + *problems);
    return Done{};
}

Status Store::refuseIfReadOnly(std::string_view what) const {
    if (!read_only_) return Done{};
    return ioError(path_ + ": " + std::string(what) +
                   " refused: the store is open read-only (make the file and its folder writable by the service user "
                   "and restart the reader to change it)");
}

// ---- settings ----

Expected<json> Store::settingLocked(const SettingSpec& spec) const {
    auto st = db_.prepare("SELECT value FROM settings WHERE key = ?", spec.key);
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    if (!*row) return spec.default_value;
    const json stored = store_detail::parseStoredJson(st->columnText(0));
    auto valid = validateSetting(spec, stored);
    if (!valid) return spec.default_value;
    return std::move(*valid);
}

Expected<SettingMap> Store::settingsLocked() const {
    SettingMap values = defaultSettings();
    auto st = db_.prepare("SELECT key, value FROM settings");
    if (!st) return st.error();
    auto rows = st->forEachRow([&](const SqliteStatement& row) {
        const SettingSpec* spec = findSetting(row.columnText(0));
        if (spec == nullptr) return; // a key this build does not know (written by another version)
        auto valid = validateSetting(*spec, store_detail::parseStoredJson(row.columnText(1)));
        if (valid) values[spec->key] = std::move(*valid);
    });
    if (!rows) return rows.error();
    return values;
}

Expected<json> Store::setting(std::string_view key) const {
    const SettingSpec* spec = findSetting(key);
    if (spec == nullptr)
        return invalidArgument("unknown setting '" + std::string(key) + "' (docs/store.md lists them)");
    const std::lock_guard lock(mutex_);
    return settingLocked(*spec);
}

Expected<std::int64_t> Store::settingInt(std::string_view key) const {
    auto v = setting(key);
    if (!v) return v.error();
    if (!v->is_number_integer()) return invalidArgument(std::string(key) + " is not an integer setting");
    return v->get<std::int64_t>();
}

Expected<double> Store::settingDouble(std::string_view key) const {
    auto v = setting(key);
    if (!v) return v.error();
    if (!v->is_number()) return invalidArgument(std::string(key) + " is not a number setting");
    return v->get<double>();
}

Expected<bool> Store::settingBool(std::string_view key) const {
    auto v = setting(key);
    if (!v) return v.error();
    if (!v->is_boolean()) return invalidArgument(std::string(key) + " is not a bool setting");
    return v->get<bool>();
}

Expected<std::string> Store::settingString(std::string_view key) const {
    auto v = setting(key);
    if (!v) return v.error();
    if (!v->is_string()) return invalidArgument(std::string(key) + " is not a string setting");
    return v->get<std::string>();
}

Expected<SettingMap> Store::settings() const {
    const std::lock_guard lock(mutex_);
    return settingsLocked();
}

Expected<std::vector<SettingState>> Store::listSettings() const {
    const std::lock_guard lock(mutex_);
    std::vector<SettingState> out;
    for (const SettingSpec& spec : settingSpecs())
        out.push_back({&spec, spec.default_value, true, 0, {}});
    auto st = db_.prepare("SELECT key, value, updated_ms FROM settings");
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

Status Store::setSetting(std::string_view key, const json& value) {
    SettingMap one;
    one.emplace(std::string(key), value);
    return setSettings(one);
}

Status Store::writeSettingsLocked(const SettingMap& values) {
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    auto st = db_.prepare("INSERT INTO settings (key, value, updated_ms) VALUES (?, ?, ?) "
                          "ON CONFLICT (key) DO UPDATE SET value = excluded.value, updated_ms = excluded.updated_ms");
    if (!st) return st.error();
    const std::int64_t now = nowMs();
    for (const auto& [key, value] : values) {
        st->reset();
        if (auto s = st->bindAll(key, value.dump(), now); !s) return s;
        if (auto s = st->run(); !s) return s;
    }
    return tx->commit();
}

Status Store::setSettings(const SettingMap& values) {
    if (auto s = refuseIfReadOnly("changing settings"); !s) return s;
    SettingMap checked;
    for (const auto& [key, value] : values) {
        if (auto s = checkJsonLimits(value); !s) return invalidArgument(key + ": " + s.error().message);
        auto valid = validateSetting(key, value);
        if (!valid) return valid.error();
        checked.emplace(key, std::move(*valid));
    }
    const std::lock_guard lock(mutex_);
    auto effective = settingsLocked();
    if (!effective) return effective.error();
    for (const auto& [key, value] : checked)
        (*effective)[key] = value;
    if (auto s = validateSettings(*effective); !s) return s;
    return writeSettingsLocked(checked);
}

Status Store::resetSetting(std::string_view key) {
    if (auto s = refuseIfReadOnly("resetting a setting"); !s) return s;
    const SettingSpec* spec = findSetting(key);
    if (spec == nullptr)
        return invalidArgument("unknown setting '" + std::string(key) + "' (docs/store.md lists them)");
    const std::lock_guard lock(mutex_);
    auto effective = settingsLocked();
    if (!effective) return effective.error();
    (*effective)[spec->key] = spec->default_value;
    if (auto s = validateSettings(*effective); !s) return s;
    return db_.run("DELETE FROM settings WHERE key = ?", spec->key);
}

// ---- counters ----

Status Store::addToCounters(const std::map<std::string, std::uint64_t>& deltas) {
    if (auto s = refuseIfReadOnly("saving counters"); !s) return s;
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
