// The store's web UI accounts and login sessions (schema v3).
#include <algorithm>

#include "server/store/store.hpp"
#include "server/store/store_internal.hpp"

namespace fima::server {
namespace {

using store_detail::checkText;
using store_detail::nowMs;

Status checkUserName(std::string_view name) {
    if (name.empty() || name.size() > 64) return invalidArgument("user name: 1 to 64 characters");
    const bool ok = std::all_of(name.begin(), name.end(), [](char c) {
        return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '_' ||
               c == '-';
    });
    if (!ok) return invalidArgument("user name: only letters, digits, '.', '_' and '-'");
    return Done{};
}

Status checkToken(std::string_view field, std::string_view value, std::size_t max_bytes) {
    if (value.empty()) return invalidArgument(std::string(field) + ": empty");
    return checkText(field, value, max_bytes);
}

UserRecord userFromRow(const SqliteStatement& row) {
    return {row.columnText(0), row.columnText(1), parseUserRole(row.columnText(2)).value_or(UserRole::Viewer),
            row.columnInt(3), row.columnInt(4)};
}

} // namespace

const char* userRoleName(UserRole role) { return role == UserRole::Admin ? "admin" : "viewer"; }

std::optional<UserRole> parseUserRole(std::string_view name) {
    if (name == "admin") return UserRole::Admin;
    if (name == "viewer") return UserRole::Viewer;
    return std::nullopt;
}

Expected<std::vector<UserRecord>> Store::users() const {
    const std::lock_guard lock(mutex_);
    auto st = db_.prepare("SELECT name, password_hash, role, created_ms, updated_ms FROM users ORDER BY name");
    if (!st) return st.error();
    std::vector<UserRecord> out;
    auto rows = st->forEachRow([&](const SqliteStatement& row) { out.push_back(userFromRow(row)); });
    if (!rows) return rows.error();
    return out;
}

Expected<std::optional<UserRecord>> Store::user(std::string_view name) const {
    const std::lock_guard lock(mutex_);
    auto st = db_.prepare("SELECT name, password_hash, role, created_ms, updated_ms FROM users WHERE name = ?", name);
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    if (!*row) return std::optional<UserRecord>{};
    return std::optional<UserRecord>{userFromRow(*st)};
}

Expected<std::int64_t> Store::userCount() const {
    const std::lock_guard lock(mutex_);
    return db_.queryInt("SELECT count(*) FROM users");
}

Status Store::addUser(const UserRecord& user, bool only_if_none) {
    if (auto s = refuseIfCannotWrite("adding a user"); !s) return s;
    if (auto s = checkUserName(user.name); !s) return s;
    if (auto s = checkToken("password hash", user.password_hash, 512); !s) return s;
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    auto count = db_.queryInt("SELECT count(*) FROM users");
    if (!count) return count.error();
    if (only_if_none && *count > 0) return invalidArgument("the first user is already set up");
    auto taken = db_.queryInt("SELECT count(*) FROM users WHERE name = ?", user.name);
    if (!taken) return taken.error();
    if (*taken > 0) return invalidArgument("user '" + user.name + "' already exists");
    const std::int64_t now = nowMs();
    if (auto s = db_.run("INSERT INTO users (name, password_hash, role, created_ms, updated_ms) VALUES (?, ?, ?, ?, ?)",
                         user.name, user.password_hash, userRoleName(user.role), now, now);
        !s)
        return s;
    return tx->commit();
}

Status Store::setUserPassword(std::string_view name, std::string_view password_hash) {
    if (auto s = refuseIfCannotWrite("changing a password"); !s) return s;
    if (auto s = checkToken("password hash", password_hash, 512); !s) return s;
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    if (auto s =
            db_.run("UPDATE users SET password_hash = ?, updated_ms = ? WHERE name = ?", password_hash, nowMs(), name);
        !s)
        return s;
    if (db_.changes() == 0) return invalidArgument("no user '" + std::string(name) + "'");
    if (auto s = db_.run("DELETE FROM sessions WHERE user_name = ?", name); !s) return s;
    if (auto s = tx->commit(); !s) return s;
    std::erase_if(memory_sessions_, [&](const auto& kv) { return kv.second.user_name == name; });
    return Done{};
}

Status Store::deleteUser(std::string_view name) {
    if (auto s = refuseIfCannotWrite("deleting a user"); !s) return s;
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    auto role = db_.queryText("SELECT role FROM users WHERE name = ?", name);
    if (!role) return invalidArgument("no user '" + std::string(name) + "'");
    if (*role == "admin") {
        auto admins = db_.queryInt("SELECT count(*) FROM users WHERE role = 'admin'");
        if (!admins) return admins.error();
        if (*admins <= 1) return invalidArgument("'" + std::string(name) + "' is the last admin: add another first");
    }
    if (auto s = db_.run("DELETE FROM sessions WHERE user_name = ?", name); !s) return s;
    if (auto s = db_.run("DELETE FROM users WHERE name = ?", name); !s) return s;
    if (auto s = tx->commit(); !s) return s;
    std::erase_if(memory_sessions_, [&](const auto& kv) { return kv.second.user_name == name; });
    return Done{};
}

void Store::rememberSession(const SessionRecord& session) {
    constexpr std::size_t kMaxMemorySessions = 1000; // logins are slowed per client (web/authenticator)
    std::erase_if(memory_sessions_, [&](const auto& kv) { return kv.second.expires_ms <= session.created_ms; });
    while (memory_sessions_.size() >= kMaxMemorySessions) {
        auto oldest =
            std::min_element(memory_sessions_.begin(), memory_sessions_.end(),
                             [](const auto& a, const auto& b) { return a.second.created_ms < b.second.created_ms; });
        memory_sessions_.erase(oldest);
    }
    memory_sessions_[session.token_hash] = session;
}

// A store that cannot take the session (read-only, degraded, its file gone, or a write the disk
// refuses) keeps it in memory: the login lasts until it expires or the process ends.
Status Store::addSession(const SessionRecord& session) {
    if (auto s = checkToken("session token hash", session.token_hash, 128); !s) return s;
    if (auto s = checkToken("CSRF token", session.csrf_token, 128); !s) return s;
    const bool writable = static_cast<bool>(refuseIfCannotWrite("logging in"));
    const std::lock_guard lock(mutex_);
    auto known = db_.queryInt("SELECT count(*) FROM users WHERE name = ?", session.user_name);
    if (!known) return known.error();
    if (*known == 0) return invalidArgument("no user '" + session.user_name + "'");
    if (writable) {
        auto stored =
            db_.run("INSERT INTO sessions (token_hash, user_name, csrf_token, created_ms, expires_ms) "
                    "VALUES (?, ?, ?, ?, ?)",
                    session.token_hash, session.user_name, session.csrf_token, session.created_ms, session.expires_ms);
        const SqliteFailure why = db_.lastFailure();
        if (stored || (why != SqliteFailure::Full && why != SqliteFailure::Io && why != SqliteFailure::ReadOnly &&
                       why != SqliteFailure::Refused))
            return stored;
    }
    rememberSession(session);
    return Done{};
}

Expected<std::optional<std::pair<SessionRecord, UserRole>>> Store::session(std::string_view token_hash,
                                                                           std::int64_t now_ms) const {
    using Found = std::optional<std::pair<SessionRecord, UserRole>>;
    const std::lock_guard lock(mutex_);
    if (const auto kept = memory_sessions_.find(token_hash); kept != memory_sessions_.end()) {
        if (kept->second.expires_ms <= now_ms) return Found{};
        auto role = db_.queryText("SELECT role FROM users WHERE name = ?", kept->second.user_name);
        if (!role) return Found{}; // the user is gone
        return Found{std::pair{kept->second, parseUserRole(*role).value_or(UserRole::Viewer)}};
    }
    auto st = db_.prepare("SELECT s.token_hash, s.user_name, s.csrf_token, s.created_ms, s.expires_ms, u.role "
                          "FROM sessions s JOIN users u ON u.name = s.user_name "
                          "WHERE s.token_hash = ? AND s.expires_ms > ?",
                          token_hash, now_ms);
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    if (!*row) return Found{};
    SessionRecord r{st->columnText(0), st->columnText(1), st->columnText(2), st->columnInt(3), st->columnInt(4)};
    return Found{std::pair{std::move(r), parseUserRole(st->columnText(5)).value_or(UserRole::Viewer)}};
}

Status Store::deleteSession(std::string_view token_hash) {
    {
        const std::lock_guard lock(mutex_);
        if (const auto kept = memory_sessions_.find(token_hash); kept != memory_sessions_.end()) {
            memory_sessions_.erase(kept);
            return Done{};
        }
    }
    if (auto s = refuseIfCannotWrite("logging out"); !s) return s;
    const std::lock_guard lock(mutex_);
    return db_.run("DELETE FROM sessions WHERE token_hash = ?", token_hash);
}

Expected<std::int64_t> Store::pruneSessions(std::int64_t now_ms) {
    {
        const std::lock_guard lock(mutex_);
        std::erase_if(memory_sessions_, [&](const auto& kv) { return kv.second.expires_ms <= now_ms; });
    }
    if (auto s = refuseIfCannotWrite("pruning sessions"); !s) return s.error();
    const std::lock_guard lock(mutex_);
    if (auto s = db_.run("DELETE FROM sessions WHERE expires_ms <= ?", now_ms); !s) return s.error();
    return db_.changes();
}

} // namespace fima::server
