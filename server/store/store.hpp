// The reader's one database file (SQLite, docs/store.md): settings, camera calibrations, the
// marker registry, the event log and counters.
//
// Durability: WAL journal, synchronous=FULL (each COMMIT is on the disk before it returns, so a
// change the UI reported as saved survives a power cut as well as a `kill -9`; NORMAL would only
// survive the process dying), foreign keys on, every change in one transaction. Opening runs
// PRAGMA quick_check and migrates an older schema.
//
// Errors are values (Error::Code::Io for the database, InvalidArgument for refused input), each
// naming the file and, for what an operator can fix (corrupt, read-only, disk full), what to do.
// A failed write changes nothing and leaves the Store usable: the service goes on with what it
// has. A store opened read-only serves every read and refuses every write.
//
// What the store can do now is its condition() (docs/store.md §9): besides read-only on purpose,
// a store opened while its disk was full (StoreOptions::serve_when_unwritable) reads and refuses
// writes until there is room, and a store whose file was removed or replaced under it (the path
// no longer names the device and inode it opened, checked before every write and at every
// commit) refuses every write: such a change would be lost at the next start.
//
// Thread-safety: thread-safe. One connection, guarded by a mutex that every public method takes
// for its whole call; calls are short (one transaction). Hot paths must not call it per frame:
// the pipeline counts in a CounterBatch and looks station ids up in a MarkerIdIndex it rebuilds
// when the registry changes (registryGeneration()).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "server/store/marker_index.hpp"
#include "server/store/settings.hpp"
#include "server/store/sqlite.hpp"

namespace fima::server {

struct StoreOptions {
    bool read_only = false; // open SQLITE_OPEN_READONLY: reads work, every write is refused
    int busy_timeout_ms = 2000;
    // Largest file size in pages of 4 KiB (PRAGMA max_page_count); 0 = no limit but the disk's.
    // A full store behaves as a full disk does: writes fail clearly, reads go on.
    std::int64_t max_pages = 0;
    // An existing store that cannot be opened for writing because its disk is full (SQLite cannot
    // make its -shm file) or refuses its files: opened anyway, its WAL index in memory (SQLite's
    // exclusive locking mode: no -shm, and no other process opens the file meanwhile). Every read
    // works, every write is refused with the reason (condition() DiskFull or Unwritable), and the
    // file is opened normally again once the disk has room (recheck(), and before each write).
    // Without it such a store is refused, as any store that cannot be opened (`fima config`).
    bool serve_when_unwritable = false;
};

// What the store can do now (Store::condition()).
enum class StoreHealth {
    Ok,         // reads and writes
    ReadOnly,   // opened read-only on purpose: reads only
    DiskFull,   // opened while its disk was full: reads only, until there is room again
    Unwritable, // opened while its files could not be written (other than a full disk): likewise
    FileGone,   // the file was removed or replaced under the running process: reads the file it
                // opened, refuses every write (it would be lost at the next start): restart
};
// "ok", "read_only", "disk_full", "unwritable", "file_gone" (the web API's /api/status).
[[nodiscard]] const char* storeHealthName(StoreHealth health);

struct StoreCondition {
    StoreHealth health = StoreHealth::Ok;
    std::string problem; // one sentence for people, without the path; empty when Ok
};

// One setting as the UI lists it.
struct SettingState {
    const SettingSpec* spec = nullptr;
    nlohmann::json value;   // the stored value, or the default
    bool is_default = true; // nothing stored for this key
    std::int64_t updated_ms = 0;
    std::string problem; // a stored value that no longer passes its rule (the default is used)
};

// NOLINTNEXTLINE(bugprone-exception-escape): json's destructor may allocate; bad_alloc there ends the process
struct CalibrationRecord {
    std::int64_t id = 0;
    std::string name;
    nlohmann::json calibration; // "fima-calibration/1"
    bool active = false;
    std::int64_t created_ms = 0;
    int camera = 1; // the camera it is of (1..kMaxCameras): each camera has at most one active
};

struct MarkerEntry {
    std::string payload; // DAH payload (marker::validatePayload)
    std::string name;    // station name for people, e.g. "Press line 3, bay 2"
    std::string note;
    std::int64_t created_ms = 0; // set by the store
    std::int64_t updated_ms = 0; // set by the store
};

struct MarkerImportReport {
    int added = 0;
    int updated = 0;
};

// A station's fields as the registry accepts them (what addMarker checks): the payload
// (marker::validatePayload, at most 255 bytes, no control character), the name (at most 200
// bytes) and the note (at most 2000, line breaks allowed), each valid UTF-8. Errors name the field
// ("payload: ...", "name: longer than 200 bytes"). Thread-safety: pure function; reentrant.
[[nodiscard]] Status validateMarkerEntry(const MarkerEntry& entry);

// The registry a fleet's document gave (schema v6, table fleet_registry; docs/fleet.md "Fleet
// registry"): where it came from, the plant's version string, when it was applied and how many
// stations it held. Written by replaceRegistry, kept across restarts; not part of a backup.
struct FleetRegistryRecord {
    std::string source;          // e.g. "mqtt topic fima/fleet/registry" (at most 300 bytes)
    std::string version;         // the document's version (1 to 64 bytes)
    std::int64_t applied_ms = 0; // set by the store when the record is written
    std::int64_t markers = 0;    // set by the store: the stations applied
};

// What replaceRegistry changed: stations added, removed, and given another name or note;
// `written`: whether anything (the registry or the record) was written at all.
struct RegistryReplaceReport {
    int added = 0;
    int removed = 0;
    int updated = 0;
    bool written = false;
    [[nodiscard]] bool registryChanged() const { return added + removed + updated > 0; }
};

enum class EventLevel { Debug = 0, Info = 1, Warning = 2, Error = 3 };
[[nodiscard]] const char* eventLevelName(EventLevel level);
[[nodiscard]] std::optional<EventLevel> parseEventLevel(std::string_view name);
// A time in ms since 1970 as UTC ISO 8601 with milliseconds, "2024-05-01T12:00:00.000Z" (the
// event export's time_utc).
[[nodiscard]] std::string utcTime(std::int64_t ms);

struct LogEvent {
    std::int64_t id = 0; // set by the store
    std::int64_t time_ms = 0;
    EventLevel level = EventLevel::Info;
    std::string source; // e.g. "camera", "modbus", "store"
    std::string message;
    std::optional<nlohmann::json> data; // structured detail
};

// A place in the event log for keyset paging: the events sort by (time_ms, id), so a page's
// first or last event says where the next page starts, whatever was appended meanwhile.
struct EventCursor {
    std::int64_t time_ms = 0;
    std::int64_t id = 0;
};

struct EventFilter {
    std::optional<std::int64_t> from_ms; // inclusive
    std::optional<std::int64_t> to_ms;   // inclusive
    EventLevel min_level = EventLevel::Debug;
    std::string source; // empty: every source
    // Empty: any; else a text the message or the source holds, ASCII letters case-folded.
    std::string text;
    std::optional<EventCursor> before; // only the events sorting before it (older)
    std::optional<EventCursor> after;  // only the events sorting after it (newer)
    int limit = 1000;                  // 1..1000000
    bool oldest_first = false;
};

enum class EventExportFormat { JsonLines, Csv };

// A web UI account (docs/http-api.md). The store keeps the password's hash as the web layer made
// it (web/password_hash.hpp) and never sees the password.
enum class UserRole { Viewer, Admin };
[[nodiscard]] const char* userRoleName(UserRole role);
[[nodiscard]] std::optional<UserRole> parseUserRole(std::string_view name);

struct UserRecord {
    std::string name;          // 1..64 of [A-Za-z0-9._-]
    std::string password_hash; // opaque to the store, 1..512 printable bytes
    UserRole role = UserRole::Viewer;
    std::int64_t created_ms = 0; // set by the store
    std::int64_t updated_ms = 0; // set by the store
};

// A login session: the token's hash (the cookie's token itself is never stored) and its CSRF token.
// Only `id` names a session outside the store and the authenticator (the web API's session list):
// the hash and the CSRF token never leave them.
struct SessionRecord {
    std::string token_hash; // 1..128 printable bytes
    std::string user_name;
    std::string csrf_token; // 1..128 printable bytes
    std::int64_t created_ms = 0;
    std::int64_t expires_ms = 0;
    std::string id{};              // random, 24 hex digits; made by addSession (v5)
    std::int64_t last_seen_ms = 0; // the last request, to a minute (touchSession); created_ms at first
    std::string client{};          // the address it logged in from, at most 64 bytes
    std::string user_agent{};      // the browser's User-Agent at login, cut to 256 bytes
};

struct RetentionReport {
    std::int64_t deleted_by_age = 0;
    std::int64_t deleted_by_count = 0;
};

// The event log's end: its last id (0: empty) and newest time_ms.
struct EventLogEnd {
    std::int64_t last_id = 0;
    std::int64_t newest_ms = 0;
};

// Which events retention deletes by age (server/store/event_retention.hpp makes them): those
// written before this run (id <= earlier_last_id) whose time_ms is before before_ms, and those of
// this run up to run_aged_last_id. The newest event is never deleted by age (SQLite gives the next
// id after the largest, so the order of appending stays the order of ids).
struct EventAgeLimit {
    std::int64_t earlier_last_id = std::numeric_limits<std::int64_t>::max();
    std::int64_t before_ms = std::numeric_limits<std::int64_t>::min();
    std::int64_t run_aged_last_id = 0;
};

class Store {
  public:
    // Opens (or creates) the store at `path`. Errors, each naming the path and what to do: the
    // folder missing or not writable; the file read-only (opened read-write); not a database, or
    // damaged (quick_check); a schema newer than this build; a migration failing.
    [[nodiscard]] static Expected<std::unique_ptr<Store>> open(const std::string& path,
                                                               const StoreOptions& options = {});

    Store(const Store&) = delete;
    Store& operator=(const Store&) = delete;
    ~Store() = default;

    [[nodiscard]] const std::string& path() const { return path_; }
    [[nodiscard]] bool readOnly() const { return read_only_; }
    // The condition as last found (cheap: no file system call).
    [[nodiscard]] StoreCondition condition() const;
    // Looks again: whether the path still names the file opened (stat of the path against the
    // device and inode recorded at open), and, when opened degraded, whether the disk has room
    // (at least kRoomToReopen free) to open it normally again, which it then does (at most once a
    // second). Called before every write too. Returns the condition after; while another call
    // holds the store, the condition as last found (that call checks for itself).
    StoreCondition recheck();
    // Free bytes for this user on the file system holding the store (statvfs), if it answers.
    [[nodiscard]] std::optional<std::uint64_t> freeBytes() const;
    static constexpr std::uint64_t kRoomToReopen = std::uint64_t{1} << 20;    // 1 MiB: the -shm, the WAL's first pages
    [[nodiscard]] int schemaVersionOpened() const { return opened_version_; } // before migrating
    // PRAGMA integrity_check over the whole file (slower than the quick_check run at open: reads
    // every page and index). Errors: the problems SQLite found, or the check failing.
    Status integrityCheck() const;

    // ---- settings ----
    // `camera` (1..kMaxCameras, docs/store.md "Several cameras"): whose values. The keys each
    // camera has (SettingSpec::per_camera: camera.*, light.*, docking.geometry) are camera 1's in
    // `settings` and the others' in `camera_settings`, each camera's own (a camera without a
    // stored value has the default, not camera 1's); the other keys are the reader's, the same
    // for every camera. A camera out of range is an error in every call.
    // The effective value of `key` (stored, or the default). Errors: an unknown key.
    [[nodiscard]] Expected<nlohmann::json> setting(std::string_view key, int camera = 1) const;
    // `key`'s value, typed (the stored one or its default); an error when the store cannot be read.
    template <typename T>
    [[nodiscard]] Expected<T> setting(SettingKey<T> key, int camera = 1) const {
        auto v = setting(key.name, camera);
        if (!v) return v.error();
        return v->template get<T>();
    }
    // The same, with the default when the store cannot be read (health() reports that): for the
    // running service, which goes on with defaults rather than stop.
    template <typename T>
    [[nodiscard]] T get(SettingKey<T> key, int camera = 1) const {
        auto v = setting(key, camera);
        return v ? *v : defaultOf(key);
    }
    // Every key's effective value, for `camera`.
    [[nodiscard]] Expected<SettingMap> settings(int camera = 1) const;
    // Every key, in registry order, with its spec, value and whether it is the default; for a
    // camera other than 1, its own keys only (the reader's are camera 1's listing).
    [[nodiscard]] Expected<std::vector<SettingState>> listSettings(int camera = 1) const;
    // Validates and stores one value. Errors: unknown key, a value breaking its rule or a rule
    // across keys (the error names the key and the rule), a reader's key for a camera other than
    // 1, the database refusing the write.
    Status setSetting(std::string_view key, const nlohmann::json& value, int camera = 1);
    // All or nothing: every value is validated, then the rules across keys over the result, then
    // one transaction stores them all. The first failure is returned and nothing is changed.
    Status setSettings(const SettingMap& values, int camera = 1);
    // Forgets the stored value of `key` (the default applies again).
    Status resetSetting(std::string_view key, int camera = 1);

    // ---- camera calibrations ----
    // Every calibration, of every camera (CalibrationRecord::camera), by id.
    [[nodiscard]] Expected<std::vector<CalibrationRecord>> calibrations() const;
    [[nodiscard]] Expected<CalibrationRecord> calibration(std::int64_t id) const;
    // `camera`'s active calibration (none: the camera has no pose until one is activated).
    [[nodiscard]] Expected<std::optional<CalibrationRecord>> activeCalibration(int camera = 1) const;
    // Validates (validateCalibrationJson) and stores a calibration of `camera` under a unique
    // name (1..100 printable bytes, unique across cameras); returns its id. It becomes the
    // camera's active one when `activate`.
    [[nodiscard]] Expected<std::int64_t> addCalibration(std::string_view name, const nlohmann::json& calibration,
                                                        bool activate = false, int camera = 1);
    // The same from a calibration file's text. Errors: not JSON, as above.
    [[nodiscard]] Expected<std::int64_t> addCalibrationText(std::string_view name, std::string_view text,
                                                            bool activate = false, int camera = 1);
    // Makes `id` the active calibration of its camera. Errors: no such id.
    Status activateCalibration(std::int64_t id);
    // Deletes `id`. Errors: no such id, or it is the active one (activate another first).
    Status deleteCalibration(std::int64_t id);

    // ---- marker registry ----
    [[nodiscard]] Expected<std::vector<MarkerEntry>> markers() const; // by payload
    [[nodiscard]] Expected<std::optional<MarkerEntry>> marker(std::string_view payload) const;
    // Adds a station. Errors: an invalid payload (marker::validatePayload, at most 255 bytes), a
    // name or note too long or not printable, the payload already registered.
    Status addMarker(const MarkerEntry& entry);
    // Changes a station's name and note. Errors: not registered, as addMarker.
    Status updateMarker(const MarkerEntry& entry);
    Status deleteMarker(std::string_view payload);
    // Imports CSV rows `payload[,name[,note]]` (an optional header `payload,name,note`), all or
    // nothing: every row is checked first, and the first bad one is reported by its line number
    // ("line 7: ..."): invalid payload, too many fields, a payload twice in the file, or (unless
    // `update_existing`) a payload already registered.
    [[nodiscard]] Expected<MarkerImportReport> importMarkersCsv(std::string_view csv, bool update_existing = false);
    // The registry indexed by ArUco id pair for id count K.
    [[nodiscard]] Expected<MarkerIdIndex> markerIdIndex(int id_count) const;
    // Every registered payload whose ids for K are `ids` (several: ambiguous, refuse).
    [[nodiscard]] Expected<std::vector<std::string>> payloadsForIds(IdPair ids, int id_count) const;
    // Every id pair that two or more registered payloads share for K.
    [[nodiscard]] Expected<std::vector<IdPairCollision>> idCollisions(int id_count) const;
    // Grows by one with every committed change of the registry (for caches such as MarkerIdIndex).
    [[nodiscard]] std::uint64_t registryGeneration() const { return registry_generation_.load(); }
    // The file's change counter as this store's connection sees it (SQLite's PRAGMA data_version):
    // it moves when another connection commits (another process: `fima config markers add`),
    // never for this store's own commits, which registryGeneration() counts. Errors: the file
    // cannot be read.
    [[nodiscard]] Expected<std::int64_t> dataVersion() const;
    // Makes the registry `markers` (payload, name, note; each validated as addMarker validates
    // them, no payload twice) and records `applied` (its source and version) in one transaction:
    // the stations absent from `markers` are removed, the new ones added, the others given the
    // name and note of `markers` (created_ms kept). Nothing is written, and the store may even be
    // read-only, when the registry already equals `markers` and the record has that source and
    // version; only the record is written when only the version or source differs (the registry
    // is then unchanged, registryGeneration too). On any error nothing changes.
    [[nodiscard]] Expected<RegistryReplaceReport> replaceRegistry(const std::vector<MarkerEntry>& markers,
                                                                  const FleetRegistryRecord& applied);
    // The record replaceRegistry wrote last, or none (the registry has never come from a fleet).
    [[nodiscard]] Expected<std::optional<FleetRegistryRecord>> fleetRegistryRecord() const;

    // ---- event log ----
    // Appends events in one transaction. Errors: an empty source or message, data not JSON-able,
    // the database refusing the write.
    Status appendEvent(const LogEvent& event);
    Status appendEvents(const std::vector<LogEvent>& events);
    // Newest first (or oldest first), at most filter.limit. Errors: a limit out of range.
    [[nodiscard]] Expected<std::vector<LogEvent>> events(const EventFilter& filter) const;
    // How many events match `filter`, its cursors and limit aside.
    [[nodiscard]] Expected<std::int64_t> countEvents(const EventFilter& filter) const;
    // Deletes events older than `retention_days` before `now_ms`, then the oldest beyond
    // `max_rows` (in the order of appending), in one transaction.
    [[nodiscard]] Expected<RetentionReport> pruneEvents(std::int64_t now_ms, int retention_days, std::int64_t max_rows);
    // The same with the events `age` names, then beyond `max_rows` (docs/store.md §5).
    [[nodiscard]] Expected<RetentionReport> pruneEvents(const EventAgeLimit& age, std::int64_t max_rows);
    [[nodiscard]] Expected<EventLogEnd> eventLogEnd() const;
    // The same with log.retention_days and log.max_rows from the settings.
    [[nodiscard]] Expected<RetentionReport> pruneEvents(std::int64_t now_ms);
    // The filtered events as JSON lines (one object a line) or CSV with a header
    // (id,time_ms,time_utc,level,source,message,data).
    [[nodiscard]] Expected<std::string> exportEvents(const EventFilter& filter, EventExportFormat format) const;

    // ---- counters ----
    // Adds every delta to its counter in one transaction (names: 1..64 of [a-z0-9_.]).
    Status addToCounters(const std::map<std::string, std::uint64_t>& deltas);
    [[nodiscard]] Expected<std::map<std::string, std::uint64_t>> counters() const;

    // ---- web UI users and sessions (not part of the configuration backup) ----
    [[nodiscard]] Expected<std::vector<UserRecord>> users() const; // by name
    [[nodiscard]] Expected<std::optional<UserRecord>> user(std::string_view name) const;
    [[nodiscard]] Expected<std::int64_t> userCount() const;
    // Adds an account. With `only_if_none`, only when there is no account yet (the first start's
    // admin; checked in the same transaction, so two first-run requests cannot both succeed).
    // Errors: a bad name or hash, the name taken, `only_if_none` with accounts present.
    Status addUser(const UserRecord& user, bool only_if_none = false);
    // Replaces the password hash and ends the user's sessions. Errors: no such user.
    Status setUserPassword(std::string_view name, std::string_view password_hash);
    // Deletes the user and its sessions. Errors: no such user, or it is the last admin.
    Status deleteUser(std::string_view name);
    // Gives the user `role`; their sessions have it from their next request (the role is read
    // with the session each time). Errors: no such user, demoting the last admin.
    Status setUserRole(std::string_view name, UserRole role);
    // Stores a session. Errors: a bad field, no such user.
    Status addSession(const SessionRecord& session);
    // The session with this token hash if it has not expired at `now_ms`, with its user's role.
    [[nodiscard]] Expected<std::optional<std::pair<SessionRecord, UserRole>>> session(std::string_view token_hash,
                                                                                      std::int64_t now_ms) const;
    Status deleteSession(std::string_view token_hash);
    // The sessions not expired at `now_ms`, of `user` (empty: everyone's), newest login first.
    [[nodiscard]] Expected<std::vector<SessionRecord>> sessions(std::string_view user, std::int64_t now_ms) const;
    // Ends the session `id` names (SessionRecord::id). Errors: no such session.
    Status deleteSessionById(std::string_view id);
    // Ends every session of `user` but the one with `keep_token_hash`; returns how many.
    [[nodiscard]] Expected<std::int64_t> deleteOtherSessions(std::string_view user, std::string_view keep_token_hash);
    // Notes a request of the session at `now_ms` (its last_seen_ms). A store that cannot write
    // answers the refusal and forgets nothing.
    Status touchSession(std::string_view token_hash, std::int64_t now_ms);
    // Deletes the sessions expired at `now_ms`; returns how many.
    [[nodiscard]] Expected<std::int64_t> pruneSessions(std::int64_t now_ms);

    // ---- backup and restore ----
    // Settings (the stored ones), calibrations and the marker registry as one JSON document:
    // {"format": "fima-config/1", "schema_version", "exported_ms", "settings": {...},
    //  "calibrations": [{name, active, created_ms, calibration}], "markers": [{payload, name, note,
    //  created_ms}]}. The event log and counters are not part of it.
    [[nodiscard]] Expected<nlohmann::json> exportConfiguration() const;
    // Replaces settings, calibrations and the registry by `document`'s, in one transaction, after
    // validating all of it. On any error nothing changes. Errors name the part: "markers[3]: ...".
    Status importConfiguration(const nlohmann::json& document);
    // A consistent copy of the whole database file at `destination` (SQLite's online backup; the
    // store stays usable), written beside it and renamed into place.
    Status backupDatabase(const std::string& destination) const;

  private:
    Store() = default;
    // Done when a write may go ahead; else the refusal: read-only, degraded, or the file gone
    // ("<path>: <what> refused: <why>; nothing of this change was saved").
    Status refuseIfCannotWrite(std::string_view what);
    StoreCondition recheckLocked();
    void reopenLocked();
    void setCondition(StoreHealth degraded, std::string degraded_problem, bool gone);
    // Why the path no longer names the file opened, or "" when it does.
    [[nodiscard]] std::string fileProblem() const;
    void installCommitGuard();
    void rememberSession(const SessionRecord& session); // a login kept in memory (mutex_ held)
    [[nodiscard]] Expected<nlohmann::json> settingLocked(const SettingSpec& spec, int camera = 1) const;
    [[nodiscard]] Expected<SettingMap> settingsLocked(int camera = 1) const;
    Status writeSettingsLocked(const SettingMap& values, int camera = 1);
    [[nodiscard]] Expected<std::vector<MarkerEntry>> markersLocked() const;
    [[nodiscard]] Expected<std::optional<FleetRegistryRecord>> fleetRecordLocked() const;
    [[nodiscard]] Expected<std::vector<CalibrationRecord>> calibrationsLocked(std::optional<std::int64_t> id) const;
    [[nodiscard]] Expected<std::vector<LogEvent>> eventsLocked(const EventFilter& filter) const;
    [[nodiscard]] Expected<RetentionReport> pruneLocked(const EventAgeLimit& age, std::int64_t max_rows);

    mutable std::mutex mutex_;
    mutable SqliteDatabase db_; // statements need a non-const connection; guarded by mutex_
    std::string path_;
    StoreOptions options_;
    bool read_only_ = false;
    int opened_version_ = 0;
    std::atomic<std::uint64_t> registry_generation_{0};
    // The file opened: its device and inode (stat at open), compared with the path's.
    std::uint64_t file_device_ = 0;
    std::uint64_t file_inode_ = 0;
    // Guarded by mutex_: the connection is the degraded one (exclusive locking, WAL index in
    // memory) and why; the WAL was emptied since the file was found gone; the last reopen try.
    StoreHealth degraded_ = StoreHealth::Ok; // Ok, DiskFull or Unwritable
    std::string degraded_problem_;
    bool gone_checkpointed_ = false;
    std::chrono::steady_clock::time_point last_reopen_{};
    // Logins while the store cannot take them (read-only, degraded, the file gone, a write the
    // disk refused): kept in memory until they expire or the process ends, so that the web UI
    // still lets people in to see what is wrong. A login is no change to the configuration.
    std::map<std::string, SessionRecord, std::less<>> memory_sessions_; // by token hash; mutex_
    // condition() without the store's mutex (a long write must not hold up a status request).
    mutable std::mutex condition_mutex_;
    StoreCondition condition_;
};

// Counts in memory (thread-safe, cheap: for the pipeline's per-frame counts) and writes the
// deltas to the store in one transaction per flush. A failed flush keeps the deltas for the next
// one, so counters stay monotonic and nothing counted is lost while the process lives; a crash
// loses at most what was counted since the last flush (counters.flush_interval_s).
// Thread-safety: thread-safe.
class CounterBatch {
  public:
    void add(const std::string& name, std::uint64_t n = 1);
    // Writes the pending deltas; on error they stay pending.
    Status flush(Store& store);
    [[nodiscard]] std::map<std::string, std::uint64_t> pending() const;

  private:
    mutable std::mutex mutex_;
    std::map<std::string, std::uint64_t> pending_;
};

} // namespace fima::server
