#include "server/store/schema.hpp"

#include <array>
#include <string>

namespace fima::server {
namespace {

// v1: the first layout. Values are JSON text (json_valid is SQLite's built-in JSON1); times are
// milliseconds since the Unix epoch (UTC).
constexpr const char* kV1 = R"sql(
CREATE TABLE settings (
  key        TEXT PRIMARY KEY NOT NULL,
  value      TEXT NOT NULL CHECK (json_valid(value)),
  updated_ms INTEGER NOT NULL
) WITHOUT ROWID;
CREATE TABLE calibrations (
  id          INTEGER PRIMARY KEY,
  name        TEXT NOT NULL UNIQUE,
  calibration TEXT NOT NULL CHECK (json_valid(calibration)),
  active      INTEGER NOT NULL DEFAULT 0 CHECK (active IN (0, 1)),
  created_ms  INTEGER NOT NULL
);
CREATE TABLE markers (
  payload    TEXT PRIMARY KEY NOT NULL,
  name       TEXT NOT NULL DEFAULT '',
  note       TEXT NOT NULL DEFAULT '',
  created_ms INTEGER NOT NULL
) WITHOUT ROWID;
CREATE TABLE events (
  id      INTEGER PRIMARY KEY,
  time_ms INTEGER NOT NULL,
  level   INTEGER NOT NULL CHECK (level BETWEEN 0 AND 3),
  source  TEXT NOT NULL,
  message TEXT NOT NULL
);
CREATE INDEX events_by_time ON events (time_ms);
)sql";

// v2: what the reader server's later parts need: structured event data and a source index for
// the UI's filter, persisted counters, markers' last change, and at most one active calibration
// enforced by the schema (v1 left it to the code: keep the newest active one).
constexpr const char* kV2 = R"sql(
ALTER TABLE events ADD COLUMN data TEXT CHECK (data IS NULL OR json_valid(data));
CREATE INDEX events_by_source_time ON events (source, time_ms);
CREATE TABLE counters (
  name       TEXT PRIMARY KEY NOT NULL,
  value      INTEGER NOT NULL CHECK (value >= 0),
  updated_ms INTEGER NOT NULL
) WITHOUT ROWID;
ALTER TABLE markers ADD COLUMN updated_ms INTEGER NOT NULL DEFAULT 0;
UPDATE markers SET updated_ms = created_ms;
UPDATE calibrations SET active = 0
  WHERE active = 1 AND id <> (SELECT max(id) FROM calibrations WHERE active = 1);
CREATE UNIQUE INDEX calibrations_one_active ON calibrations (active) WHERE active = 1;
)sql";

// v3: the web UI's accounts and login sessions. Only hashes are stored: the password's (PBKDF2,
// web/password_hash.hpp) and the session token's (SHA-256), so a copy of the file logs nobody in.
// A user's sessions go with the user.
constexpr const char* kV3 = R"sql(
CREATE TABLE users (
  name          TEXT PRIMARY KEY NOT NULL,
  password_hash TEXT NOT NULL,
  role          TEXT NOT NULL CHECK (role IN ('admin', 'viewer')),
  created_ms    INTEGER NOT NULL,
  updated_ms    INTEGER NOT NULL
) WITHOUT ROWID;
CREATE TABLE sessions (
  token_hash TEXT PRIMARY KEY NOT NULL,
  user_name  TEXT NOT NULL REFERENCES users (name) ON DELETE CASCADE,
  csrf_token TEXT NOT NULL,
  created_ms INTEGER NOT NULL,
  expires_ms INTEGER NOT NULL
) WITHOUT ROWID;
CREATE INDEX sessions_by_expiry ON sessions (expires_ms);
CREATE INDEX sessions_by_user ON sessions (user_name);
)sql";

// v4: several cameras (docs/server.md "Several cameras"): the settings of cameras 2-4 of the
// keys each camera has (camera 1's stay in `settings`), and each calibration's camera, with one
// active calibration per camera.
constexpr const char* kV4 = R"sql(
CREATE TABLE camera_settings (
  camera     INTEGER NOT NULL CHECK (camera BETWEEN 2 AND 4),
  key        TEXT NOT NULL,
  value      TEXT NOT NULL CHECK (json_valid(value)),
  updated_ms INTEGER NOT NULL,
  PRIMARY KEY (camera, key)
) WITHOUT ROWID;
ALTER TABLE calibrations ADD COLUMN camera INTEGER NOT NULL DEFAULT 1 CHECK (camera BETWEEN 1 AND 4);
DROP INDEX calibrations_one_active;
CREATE UNIQUE INDEX calibrations_one_active ON calibrations (camera, active) WHERE active = 1;
)sql";

// v5: the sessions a user or an admin lists and ends (docs/http-api.md "Sessions"): a random id
// that names a session without its token's hash, when it was last used, and where it logged in
// from. The sessions from before get an id each and their login time as last seen.
constexpr const char* kV5 = R"sql(
ALTER TABLE sessions ADD COLUMN id TEXT;
UPDATE sessions SET id = lower(hex(randomblob(12)));
CREATE UNIQUE INDEX sessions_by_id ON sessions (id);
ALTER TABLE sessions ADD COLUMN last_seen_ms INTEGER NOT NULL DEFAULT 0;
UPDATE sessions SET last_seen_ms = created_ms;
ALTER TABLE sessions ADD COLUMN client TEXT NOT NULL DEFAULT '';
ALTER TABLE sessions ADD COLUMN user_agent TEXT NOT NULL DEFAULT '';
)sql";

// v6: the marker registry a fleet's document gave (server/fleet/fleet_registry.hpp, docs/fleet.md
// "Fleet registry"): which document was applied last, from where and when, so that a reader
// started without its broker still says which version it holds. One row at most.
constexpr const char* kV6 = R"sql(
CREATE TABLE fleet_registry (
  id         INTEGER PRIMARY KEY CHECK (id = 1),
  source     TEXT NOT NULL,
  version    TEXT NOT NULL,
  applied_ms INTEGER NOT NULL,
  markers    INTEGER NOT NULL CHECK (markers >= 0)
);
)sql";

constexpr std::array kMigrations{
    Migration{1, "settings, calibrations, marker registry, event log", kV1},
    Migration{2, "event data and source index, counters, markers.updated_ms, one active calibration", kV2},
    Migration{3, "web UI users and login sessions", kV3},
    Migration{4, "each camera's settings and calibrations", kV4},
    Migration{5, "session ids, last use and origin", kV5},
    Migration{6, "the fleet registry's version applied", kV6},
};
static_assert(kMigrations.size() == kSchemaVersion);

} // namespace

std::span<const Migration> migrations() { return kMigrations; }

Expected<MigrationReport> migrateSchema(SqliteDatabase& db, bool read_only) {
    auto version = db.queryInt("PRAGMA user_version");
    if (!version) return version.error();
    MigrationReport report{static_cast<int>(*version), static_cast<int>(*version)};
    if (*version > kSchemaVersion) {
        return db.failure("the store has schema version " + std::to_string(*version) + ", newer than this build of " +
                          "FiMa-Reader knows (" + std::to_string(kSchemaVersion) +
                          "): run the FiMa-Reader that wrote it, or restore a configuration backup into a new store");
    }
    if (*version < 0) return db.failure("the store has an invalid schema version " + std::to_string(*version));
    if (*version == 0) {
        auto tables = db.queryInt("SELECT count(*) FROM sqlite_schema");
        if (!tables) return tables.error();
        if (*tables > 0) {
            return db.failure("the file is an SQLite database but not a FiMa store (it has tables and no schema "
                              "version): point the reader at another file");
        }
    }
    if (*version == kSchemaVersion) return report;
    if (read_only) {
        return db.failure("the store has schema version " + std::to_string(*version) + " and needs migrating to " +
                          std::to_string(kSchemaVersion) + ", which a read-only store cannot do: open it read-write");
    }
    for (const Migration& m : kMigrations) {
        if (m.to_version <= *version) continue;
        auto tx = SqliteTransaction::begin(db);
        if (!tx) return tx.error();
        const std::string step = "migration to schema v" + std::to_string(m.to_version) + " (" + m.description + ")";
        if (auto s = db.exec(m.sql); !s) return Error{s.error().code, step + " failed: " + s.error().message};
        // PRAGMA takes no parameters; the version is this build's own constant, not outside input.
        if (auto s = db.exec("PRAGMA user_version = " + std::to_string(m.to_version)); !s) return s.error();
        if (auto s = tx->commit(); !s) return Error{s.error().code, step + " failed: " + s.error().message};
        report.to_version = m.to_version;
    }
    return report;
}

} // namespace fima::server
