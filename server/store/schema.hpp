// The store's schema: `PRAGMA user_version` is its version, and an ordered list of migrations
// takes a file from any older version to the current one, each step in one transaction (the SQL
// and the new user_version commit together, or neither does). docs/store.md lists the tables.
// Thread-safety: functions over a thread-bound SqliteDatabase; call from the thread that owns it.
#pragma once

#include <span>

#include "server/store/sqlite.hpp"

namespace fima::server {

// The schema version this build writes. A file with a higher user_version is refused.
inline constexpr int kSchemaVersion = 6;

struct Migration {
    int to_version;          // user_version after this step; steps run in order 1, 2, ...
    const char* description; // what it changes, for the event log and docs/store.md
    const char* sql;         // fixed SQL (no values); runs inside the step's transaction
};

// Every migration, in order: migrations()[i].to_version == i + 1. migrations()[0] creates the
// first layout (v1) in an empty file.
[[nodiscard]] std::span<const Migration> migrations();

struct MigrationReport {
    int from_version = 0;
    int to_version = 0;
};

// Brings the database to kSchemaVersion. Errors: a version newer than this build knows; a file
// with tables but user_version 0 (not a FiMa store); a step failing (that step is rolled back:
// the file stays at the last version that committed, and the error names the step).
// `read_only`: nothing is written; an older version is an error (it needs a migration).
[[nodiscard]] Expected<MigrationReport> migrateSchema(SqliteDatabase& db, bool read_only);

} // namespace fima::server
