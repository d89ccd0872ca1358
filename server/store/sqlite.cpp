#include "server/store/sqlite.hpp"

#include <sqlite3.h>

namespace fima::server {
namespace {

// What an operator can do about the failures that are not bugs.
const char* remedy(SqliteFailure failure) {
    switch (failure) {
    case SqliteFailure::Full:
        return "; the disk holding the store is full (or the store reached its size limit): free space; "
               "nothing of this change was saved";
    case SqliteFailure::ReadOnly:
        return "; the store cannot be written: check the permissions of the file and its folder and whether "
               "the file system is mounted read-only; nothing of this change was saved";
    case SqliteFailure::Corrupt:
        return "; the file is not a FiMa store or is damaged: move it aside and restore a backup, or let the "
               "reader create a new one with the defaults";
    case SqliteFailure::Busy:
        return "; another process holds the store's lock (is a second reader running on the same file?)";
    case SqliteFailure::CantOpen:
        return "; check that the folder exists and that the service user may read and write it";
    case SqliteFailure::Io:
        return "; the system refused to read or write the store's files (a failing disk, or a file system that "
               "went read-only): check the disk and the system log; nothing of this change was saved";
    case SqliteFailure::Other:
    case SqliteFailure::Constraint:
    case SqliteFailure::Refused:
        break;
    }
    return "";
}

} // namespace

SqliteFailure sqliteFailure(int result_code) {
    switch (result_code & 0xff) {
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
        return SqliteFailure::Busy;
    case SQLITE_READONLY:
    case SQLITE_PERM:
        return SqliteFailure::ReadOnly;
    case SQLITE_FULL:
        return SqliteFailure::Full;
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
        return SqliteFailure::Corrupt;
    case SQLITE_CANTOPEN:
        return SqliteFailure::CantOpen;
    case SQLITE_CONSTRAINT:
        return SqliteFailure::Constraint;
    case SQLITE_IOERR:
        return SqliteFailure::Io;
    default:
        return SqliteFailure::Other;
    }
}

// ---- SqliteStatement ----

SqliteStatement::SqliteStatement(SqliteStatement&& other) noexcept
    : db_(std::exchange(other.db_, nullptr)), stmt_(std::exchange(other.stmt_, nullptr)) {}

SqliteStatement& SqliteStatement::operator=(SqliteStatement&& other) noexcept {
    if (this != &other) {
        sqlite3_finalize(stmt_);
        db_ = std::exchange(other.db_, nullptr);
        stmt_ = std::exchange(other.stmt_, nullptr);
    }
    return *this;
}

SqliteStatement::~SqliteStatement() { sqlite3_finalize(stmt_); }

Status SqliteStatement::bind(int index, std::int64_t value) {
    const int rc = sqlite3_bind_int64(stmt_, index, value);
    if (rc != SQLITE_OK) return db_->noteError(rc, "binding a parameter");
    return Done{};
}

Status SqliteStatement::bind(int index, double value) {
    const int rc = sqlite3_bind_double(stmt_, index, value);
    if (rc != SQLITE_OK) return db_->noteError(rc, "binding a parameter");
    return Done{};
}

Status SqliteStatement::bind(int index, std::string_view text) {
    const int rc = sqlite3_bind_text64(stmt_, index, text.data(), text.size(), SQLITE_TRANSIENT, SQLITE_UTF8);
    if (rc != SQLITE_OK) return db_->noteError(rc, "binding a parameter");
    return Done{};
}

Status SqliteStatement::bind(int index, std::nullptr_t) {
    const int rc = sqlite3_bind_null(stmt_, index);
    if (rc != SQLITE_OK) return db_->noteError(rc, "binding a parameter");
    return Done{};
}

Expected<bool> SqliteStatement::step() {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    const char* sql = sqlite3_sql(stmt_);
    Error e = db_->noteError(rc, std::string("running ") + (sql != nullptr ? sql : "a statement"));
    sqlite3_reset(stmt_);
    return e;
}

Status SqliteStatement::run() {
    for (;;) {
        auto row = step();
        if (!row) return row.error();
        if (!*row) return Done{};
    }
}

void SqliteStatement::reset() { sqlite3_reset(stmt_); }

std::int64_t SqliteStatement::columnInt(int column) const { return sqlite3_column_int64(stmt_, column); }

double SqliteStatement::columnDouble(int column) const { return sqlite3_column_double(stmt_, column); }

std::string SqliteStatement::columnText(int column) const {
    const auto* text = sqlite3_column_text(stmt_, column);
    if (text == nullptr) return {};
    return {reinterpret_cast<const char*>(text), static_cast<std::size_t>(sqlite3_column_bytes(stmt_, column))};
}

bool SqliteStatement::columnIsNull(int column) const { return sqlite3_column_type(stmt_, column) == SQLITE_NULL; }

std::optional<std::string> SqliteStatement::columnOptionalText(int column) const {
    if (columnIsNull(column)) return std::nullopt;
    return columnText(column);
}

// ---- SqliteDatabase ----

SqliteDatabase::SqliteDatabase(SqliteDatabase&& other) noexcept
    : db_(std::exchange(other.db_, nullptr)), path_(std::move(other.path_)), last_failure_(other.last_failure_),
      guard_(std::move(other.guard_)) {}

SqliteDatabase& SqliteDatabase::operator=(SqliteDatabase&& other) noexcept {
    if (this != &other) {
        sqlite3_close_v2(db_);
        db_ = std::exchange(other.db_, nullptr);
        path_ = std::move(other.path_);
        last_failure_ = other.last_failure_;
        guard_ = std::move(other.guard_);
    }
    return *this;
}

// close_v2: statements still alive (a bug) would keep the connection as a zombie instead of
// leaking it; every statement here is RAII, so it closes at once.
SqliteDatabase::~SqliteDatabase() { sqlite3_close_v2(db_); }

Expected<SqliteDatabase> SqliteDatabase::open(const std::string& path, const OpenOptions& options) {
    int flags = SQLITE_OPEN_URI | SQLITE_OPEN_NOMUTEX;
    if (options.read_only) {
        flags |= SQLITE_OPEN_READONLY;
    } else {
        flags |= SQLITE_OPEN_READWRITE;
        if (options.create) flags |= SQLITE_OPEN_CREATE;
    }
    // A URI so that a path holding '?' or '#' stays a path; immutable=1 where asked.
    std::string uri = "file:";
    for (const char c : path) {
        if (c == '?' || c == '#' || c == '%') {
            static constexpr char kHex[] = "0123456789ABCDEF";
            uri += '%';
            uri += kHex[(static_cast<unsigned char>(c) >> 4) & 0xf];
            uri += kHex[static_cast<unsigned char>(c) & 0xf];
        } else {
            uri += c;
        }
    }
    if (options.immutable) uri += "?immutable=1";

    SqliteDatabase db;
    db.path_ = path;
    const int rc = sqlite3_open_v2(uri.c_str(), &db.db_, flags, nullptr);
    if (rc != SQLITE_OK) {
        if (db.db_ == nullptr) return ioError(path + ": cannot open the store: out of memory");
        return db.noteError(sqlite3_extended_errcode(db.db_), "cannot open the store");
    }
    sqlite3_extended_result_codes(db.db_, 1);
    sqlite3_busy_timeout(db.db_, options.busy_timeout_ms);
    return db;
}

void SqliteDatabase::setCommitGuard(CommitGuard guard) {
    if (db_ == nullptr) return;
    if (!guard) {
        sqlite3_commit_hook(db_, nullptr, nullptr);
        guard_.reset();
        return;
    }
    guard_ = std::make_unique<Guard>(Guard{std::move(guard), {}});
    sqlite3_commit_hook(
        db_,
        [](void* state) -> int {
            auto* g = static_cast<Guard*>(state);
            g->refusal = g->check();
            return g->refusal.empty() ? 0 : 1; // non-zero: the COMMIT becomes a ROLLBACK
        },
        guard_.get());
}

Expected<SqliteStatement> SqliteDatabase::prepare(std::string_view sql) {
    if (db_ == nullptr) return failure("the store's connection is closed (it could not be opened again)");
    sqlite3_stmt* stmt = nullptr;
    const int rc = sqlite3_prepare_v2(db_, sql.data(), static_cast<int>(sql.size()), &stmt, nullptr);
    if (rc != SQLITE_OK) {
        sqlite3_finalize(stmt);
        return noteError(sqlite3_extended_errcode(db_), "preparing " + std::string(sql));
    }
    return SqliteStatement(this, stmt);
}

Status SqliteDatabase::exec(std::string_view sql) {
    if (db_ == nullptr) return failure("the store's connection is closed (it could not be opened again)");
    const std::string text(sql);
    char* message = nullptr;
    const int rc = sqlite3_exec(db_, text.c_str(), nullptr, nullptr, &message);
    sqlite3_free(message); // the same text as sqlite3_errmsg, which error() reads
    if (rc != SQLITE_OK) {
        const auto first_line = text.substr(0, text.find('\n'));
        return noteError(sqlite3_extended_errcode(db_), "running " + first_line);
    }
    return Done{};
}

std::int64_t SqliteDatabase::changes() const { return sqlite3_changes64(db_); }

std::int64_t SqliteDatabase::lastInsertRowid() const { return sqlite3_last_insert_rowid(db_); }

Error SqliteDatabase::error(int rc, std::string_view what) const {
    std::string message = path_ + ": " + std::string(what) + ": ";
    const char* sqlite_message = db_ != nullptr ? sqlite3_errmsg(db_) : nullptr;
    message +=
        sqlite_message != nullptr && (rc & 0xff) == (sqlite3_errcode(db_) & 0xff) ? sqlite_message : sqlite3_errstr(rc);
    message += " (SQLite code " + std::to_string(rc) + ")";
    message += remedy(sqliteFailure(rc));
    return ioError(std::move(message));
}

Error SqliteDatabase::noteError(int rc, std::string_view what) {
    if (rc == SQLITE_CONSTRAINT_COMMITHOOK && guard_ && !guard_->refusal.empty()) {
        last_failure_ = SqliteFailure::Refused;
        return failure(guard_->refusal);
    }
    last_failure_ = sqliteFailure(rc);
    return error(rc, what);
}

Error SqliteDatabase::failure(std::string message) const { return ioError(path_ + ": " + std::move(message)); }

// ---- SqliteTransaction ----

Expected<SqliteTransaction> SqliteTransaction::begin(SqliteDatabase& db) {
    if (auto s = db.exec("BEGIN IMMEDIATE"); !s) return s.error();
    return SqliteTransaction(&db);
}

SqliteTransaction::~SqliteTransaction() {
    // ROLLBACK fails only when SQLite already rolled back (e.g. after SQLITE_FULL); nothing to do.
    if (db_ != nullptr && sqlite3_get_autocommit(db_->handle()) == 0) (void)db_->exec("ROLLBACK");
}

Status SqliteTransaction::commit() {
    SqliteDatabase* db = std::exchange(db_, nullptr);
    if (auto s = db->exec("COMMIT"); !s) {
        if (sqlite3_get_autocommit(db->handle()) == 0) (void)db->exec("ROLLBACK");
        return s.error();
    }
    return Done{};
}

} // namespace fima::server
