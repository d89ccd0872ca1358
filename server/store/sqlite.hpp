// A thin RAII layer over the sqlite3 C API: a connection, prepared statements whose values are
// always bound parameters (never spliced into SQL text), and transactions that roll back unless
// committed. Every failure is an Error whose message names the database file, what was being
// done, SQLite's own message and its result code, plus what to do for the failures an operator
// can fix (disk full, read-only, corrupt).
// Thread-safety: thread-bound. A SqliteDatabase and its statements are used by one thread at a
// time (the connection is opened SQLITE_OPEN_NOMUTEX); Store serialises its calls with a mutex.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>

#include "core/common/expected.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace fima::server {

class SqliteDatabase;

// What an Error from this layer was caused by, for callers that react differently (a full disk
// is reported to the operator; a busy database is retried). Decided from SQLite's result code.
enum class SqliteFailure {
    Other,
    Busy,       // SQLITE_BUSY / SQLITE_LOCKED: another connection held the lock past the timeout
    ReadOnly,   // SQLITE_READONLY, or the store was opened read-only
    Full,       // SQLITE_FULL: the disk (or the store's page limit) is full
    Corrupt,    // SQLITE_CORRUPT / SQLITE_NOTADB: not a database, or a damaged one
    CantOpen,   // SQLITE_CANTOPEN: the file or its folder cannot be opened or created
    Constraint, // SQLITE_CONSTRAINT: a UNIQUE, CHECK or FOREIGN KEY rule refused the change
    Io,         // SQLITE_IOERR: the system refused a read or write (a failing disk, a file system gone read-only)
    Refused,    // the connection's commit guard refused the commit (setCommitGuard): nothing was saved
};
[[nodiscard]] SqliteFailure sqliteFailure(int result_code);

class SqliteStatement {
  public:
    SqliteStatement() = default;
    SqliteStatement(const SqliteStatement&) = delete;
    SqliteStatement& operator=(const SqliteStatement&) = delete;
    SqliteStatement(SqliteStatement&& other) noexcept;
    SqliteStatement& operator=(SqliteStatement&& other) noexcept;
    ~SqliteStatement();

    // Binds parameter `index` (1-based). Errors only for a bad index (a bug) or out of memory.
    Status bind(int index, std::int64_t value);
    Status bind(int index, int value) { return bind(index, static_cast<std::int64_t>(value)); }
    Status bind(int index, double value);
    Status bind(int index, std::string_view text); // copied by SQLite (SQLITE_TRANSIENT)
    Status bind(int index, const std::string& text) { return bind(index, std::string_view(text)); }
    Status bind(int index, const char* text) { return bind(index, std::string_view(text)); }
    Status bind(int index, std::nullptr_t);
    template <typename T>
    Status bind(int index, const std::optional<T>& value) {
        return value ? bind(index, *value) : bind(index, nullptr);
    }

    // Binds `args` to parameters 1..n in order.
    template <typename... Args>
    Status bindAll(const Args&... args) {
        int index = 0;
        Status status = Done{};
        ((status = status ? bind(++index, args) : status), ...);
        return status;
    }

    // Runs one step: true when a row is ready to read, false when the statement is done.
    [[nodiscard]] Expected<bool> step();
    // Steps to the end (for statements that return no rows).
    Status run();
    // Steps through every row, calling `on_row(*this)` for each.
    template <typename OnRow>
    Status forEachRow(OnRow&& on_row) {
        for (;;) {
            auto row = step();
            if (!row) return row.error();
            if (!*row) return Done{};
            on_row(static_cast<const SqliteStatement&>(*this));
        }
    }
    // Makes the statement ready to run again; bindings stay.
    void reset();

    [[nodiscard]] std::int64_t columnInt(int column) const;
    [[nodiscard]] double columnDouble(int column) const;
    [[nodiscard]] std::string columnText(int column) const; // "" for NULL
    [[nodiscard]] bool columnIsNull(int column) const;
    [[nodiscard]] std::optional<std::string> columnOptionalText(int column) const;

  private:
    friend class SqliteDatabase;
    SqliteStatement(SqliteDatabase* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}
    SqliteDatabase* db_ = nullptr;
    sqlite3_stmt* stmt_ = nullptr;
};

class SqliteDatabase {
  public:
    struct OpenOptions {
        bool read_only = false; // SQLITE_OPEN_READONLY; otherwise read-write, created if missing
        bool create = true;     // with !read_only: create the file when it does not exist
        bool immutable = false; // URI immutable=1: no locks, no WAL (a read-only medium)
        int busy_timeout_ms = 2000;
    };

    SqliteDatabase() = default;
    SqliteDatabase(const SqliteDatabase&) = delete;
    SqliteDatabase& operator=(const SqliteDatabase&) = delete;
    SqliteDatabase(SqliteDatabase&& other) noexcept;
    SqliteDatabase& operator=(SqliteDatabase&& other) noexcept;
    ~SqliteDatabase();

    // Opens `path`. Errors (Io): the file cannot be opened or created; message names the path.
    // SQLite opens lazily: a file that is not a database is found by the first statement. A
    // default-constructed (or moved-from) connection is closed: prepare() and exec() fail on it.
    [[nodiscard]] static Expected<SqliteDatabase> open(const std::string& path, const OpenOptions& options);

    // Prepares one statement. Values belong in `?` parameters, bound with bind()/bindAll().
    [[nodiscard]] Expected<SqliteStatement> prepare(std::string_view sql);
    // Prepares `sql` and binds `args` to its parameters in order.
    template <typename... Args>
    [[nodiscard]] Expected<SqliteStatement> prepare(std::string_view sql, const Args&... args) {
        auto statement = prepare(sql);
        if (!statement) return statement;
        if (auto bound = statement->bindAll(args...); !bound) return bound.error();
        return statement;
    }
    // Prepares, binds and runs a statement that returns no rows.
    template <typename... Args>
    Status run(std::string_view sql, const Args&... args) {
        auto statement = prepare(sql, args...);
        if (!statement) return statement.error();
        return statement->run();
    }
    // Runs fixed SQL text (schema, pragmas): several statements, no parameters, no values.
    Status exec(std::string_view sql);

    // The first column of the first row of `sql` as an integer / text (error when no row).
    template <typename... Args>
    [[nodiscard]] Expected<std::int64_t> queryInt(std::string_view sql, const Args&... args) {
        return queryFirst<std::int64_t>(sql, args...);
    }
    template <typename... Args>
    [[nodiscard]] Expected<std::string> queryText(std::string_view sql, const Args&... args) {
        return queryFirst<std::string>(sql, args...);
    }

    [[nodiscard]] std::int64_t changes() const;
    [[nodiscard]] std::int64_t lastInsertRowid() const;
    [[nodiscard]] const std::string& path() const { return path_; }
    [[nodiscard]] bool isOpen() const { return db_ != nullptr; }
    [[nodiscard]] sqlite3* handle() const { return db_; }

    // Asked just before every commit of this connection, an explicit COMMIT or a statement's own
    // (sqlite3_commit_hook): a non-empty answer turns the commit into a rollback, and the failing
    // statement's error is "<path>: <the answer>" (failure kind Refused). It must not use this
    // connection. The Store uses it to refuse a change that would go to a file the path no longer
    // names (docs/store.md §9).
    using CommitGuard = std::function<std::string()>;
    void setCommitGuard(CommitGuard guard);

    // The Error for result code `rc` while doing `what`: "<path>: <what>: <sqlite message>
    // (<code name>)", and for the codes an operator can act on, what to do.
    [[nodiscard]] Error error(int rc, std::string_view what) const;
    // The failure kind of the last error this connection reported (Other when none).
    [[nodiscard]] SqliteFailure lastFailure() const { return last_failure_; }
    [[nodiscard]] Error failure(std::string message) const;

  private:
    friend class SqliteStatement;
    Error noteError(int rc, std::string_view what);
    template <typename T, typename... Args>
    Expected<T> queryFirst(std::string_view sql, const Args&... args) {
        auto statement = prepare(sql, args...);
        if (!statement) return statement.error();
        auto row = statement->step();
        if (!row) return row.error();
        if (!*row) return failure("no row from: " + std::string(sql));
        if constexpr (std::is_same_v<T, std::string>) {
            return statement->columnText(0);
        } else {
            return statement->columnInt(0);
        }
    }
    struct Guard {
        CommitGuard check;
        std::string refusal; // the last answer that refused a commit
    };
    sqlite3* db_ = nullptr;
    std::string path_;
    SqliteFailure last_failure_ = SqliteFailure::Other;
    std::unique_ptr<Guard> guard_; // on the heap: SQLite holds its address across moves
};

// A transaction: BEGIN IMMEDIATE (takes the write lock at once, so a busy database waits at the
// start, within the busy timeout, instead of failing at the first write), COMMIT by commit(),
// ROLLBACK when destroyed uncommitted (an early return on error undoes everything).
class SqliteTransaction {
  public:
    [[nodiscard]] static Expected<SqliteTransaction> begin(SqliteDatabase& db);
    SqliteTransaction(const SqliteTransaction&) = delete;
    SqliteTransaction& operator=(const SqliteTransaction&) = delete;
    SqliteTransaction(SqliteTransaction&& other) noexcept : db_(std::exchange(other.db_, nullptr)) {}
    SqliteTransaction& operator=(SqliteTransaction&&) = delete;
    ~SqliteTransaction();

    // Commits. On failure the transaction is rolled back and nothing it did remains.
    Status commit();

  private:
    explicit SqliteTransaction(SqliteDatabase* db) : db_(db) {}
    SqliteDatabase* db_ = nullptr;
};

} // namespace fima::server
