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

// A session's columns, in this order, in every query that reads sessions.
constexpr const char* kSessionColumns =
    "s.token_hash, s.user_name, s.csrf_token, s.created_ms, s.expires_ms, s.id, s.last_seen_ms, s.client, s.user_agent";

SessionRecord sessionFromRow(const SqliteStatement& row) {
    SessionRecord r{row.columnText(0), row.columnText(1), row.columnText(2), row.columnInt(3), row.columnInt(4)};
    r.id = row.columnText(5);
    r.last_seen_ms = row.columnInt(6);
    r.client = row.columnText(7);
    r.user_agent = row.columnText(8);
    return r;
}

// Text from a request kept for people to read (the client's address, its User-Agent): at most
// `max_bytes`, control characters and bytes past ASCII as '?', so that it is always storable.
std::string printableCut(std::string_view text, std::size_t max_bytes) {
    std::string out(text.substr(0, max_bytes));
    for (char& c : out) {
        const auto u = static_cast<unsigned char>(c);
        if (u < 0x20 || u >= 0x7f) c = '?';
    }
    return out;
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

Status Store::setUserRole(std::string_view name, UserRole role) {
    if (auto s = refuseIfCannotWrite("changing a role"); !s) return s;
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    auto current = db_.queryText("SELECT role FROM users WHERE name = ?", name);
    if (!current) return invalidArgument("no user '" + std::string(name) + "'");
    if (*current == "admin" && role != UserRole::Admin) {
        // Checked in the same transaction: two admins demoting each other cannot both succeed.
        auto admins = db_.queryInt("SELECT count(*) FROM users WHERE role = 'admin'");
        if (!admins) return admins.error();
        if (*admins <= 1)
            return invalidArgument("'" + std::string(name) + "' is the last admin: make another user admin first");
    }
    if (auto s = db_.run("UPDATE users SET role = ?, updated_ms = ? WHERE name = ?", userRoleName(role), nowMs(), name);
        !s)
        return s;
    return tx->commit();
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
Status Store::addSession(const SessionRecord& given) {
    if (auto s = checkToken("session token hash", given.token_hash, 128); !s) return s;
    if (auto s = checkToken("CSRF token", given.csrf_token, 128); !s) return s;
    SessionRecord session = given;
    session.last_seen_ms = session.created_ms;
    session.client = printableCut(session.client, 64);
    session.user_agent = printableCut(session.user_agent, 256);
    const bool writable = static_cast<bool>(refuseIfCannotWrite("logging in"));
    const std::lock_guard lock(mutex_);
    auto known = db_.queryInt("SELECT count(*) FROM users WHERE name = ?", session.user_name);
    if (!known) return known.error();
    if (*known == 0) return invalidArgument("no user '" + session.user_name + "'");
    // The id is the store's own (SQLite's randomness, on a read-only connection too): nothing a
    // caller gives can collide with another session's on purpose.
    auto id = db_.queryText("SELECT lower(hex(randomblob(12)))");
    if (!id) return id.error();
    session.id = std::move(*id);
    if (writable) {
        auto stored = db_.run("INSERT INTO sessions (token_hash, user_name, csrf_token, created_ms, expires_ms, id, "
                              "last_seen_ms, client, user_agent) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                              session.token_hash, session.user_name, session.csrf_token, session.created_ms,
                              session.expires_ms, session.id, session.last_seen_ms, session.client, session.user_agent);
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
    auto st = db_.prepare(std::string("SELECT ") + kSessionColumns +
                              ", u.role FROM sessions s JOIN users u ON u.name = s.user_name "
                              "WHERE s.token_hash = ? AND s.expires_ms > ?",
                          token_hash, now_ms);
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    if (!*row) return Found{};
    return Found{std::pair{sessionFromRow(*st), parseUserRole(st->columnText(9)).value_or(UserRole::Viewer)}};
}

Expected<std::vector<SessionRecord>> Store::sessions(std::string_view user, std::int64_t now_ms) const {
    const std::lock_guard lock(mutex_);
    auto st = db_.prepare(std::string("SELECT ") + kSessionColumns +
                              " FROM sessions s WHERE (?1 = '' OR s.user_name = ?1) AND s.expires_ms > ?2",
                          user, now_ms);
    if (!st) return st.error();
    std::vector<SessionRecord> out;
    auto rows = st->forEachRow([&](const SqliteStatement& row) { out.push_back(sessionFromRow(row)); });
    if (!rows) return rows.error();
    for (const auto& [hash, kept] : memory_sessions_) {
        if (kept.expires_ms > now_ms && (user.empty() || kept.user_name == user)) out.push_back(kept);
    }
    std::sort(out.begin(), out.end(), [](const SessionRecord& a, const SessionRecord& b) {
        return a.created_ms != b.created_ms ? a.created_ms > b.created_ms : a.id < b.id;
    });
    return out;
}

Status Store::deleteSessionById(std::string_view id) {
    {
        const std::lock_guard lock(mutex_);
        const auto kept = std::find_if(memory_sessions_.begin(), memory_sessions_.end(),
                                       [&](const auto& kv) { return kv.second.id == id; });
        if (kept != memory_sessions_.end()) {
            memory_sessions_.erase(kept);
            return Done{};
        }
    }
    if (auto s = refuseIfCannotWrite("ending a session"); !s) return s;
    const std::lock_guard lock(mutex_);
    if (auto s = db_.run("DELETE FROM sessions WHERE id = ?", id); !s) return s;
    if (db_.changes() == 0) return invalidArgument("no such session");
    return Done{};
}

Expected<std::int64_t> Store::deleteOtherSessions(std::string_view user, std::string_view keep_token_hash) {
    std::int64_t ended = 0;
    {
        const std::lock_guard lock(mutex_);
        ended += static_cast<std::int64_t>(std::erase_if(memory_sessions_, [&](const auto& kv) {
            return kv.second.user_name == user && kv.first != keep_token_hash;
        }));
    }
    if (auto s = refuseIfCannotWrite("ending sessions"); !s) return s.error();
    const std::lock_guard lock(mutex_);
    if (auto s = db_.run("DELETE FROM sessions WHERE user_name = ? AND token_hash <> ?", user, keep_token_hash); !s)
        return s.error();
    return ended + db_.changes();
}

Status Store::touchSession(std::string_view token_hash, std::int64_t now_ms) {
    {
        const std::lock_guard lock(mutex_);
        if (const auto kept = memory_sessions_.find(token_hash); kept != memory_sessions_.end()) {
            kept->second.last_seen_ms = std::max(kept->second.last_seen_ms, now_ms);
            return Done{};
        }
    }
    if (auto s = refuseIfCannotWrite("noting a session's use"); !s) return s;
    const std::lock_guard lock(mutex_);
    return db_.run("UPDATE sessions SET last_seen_ms = ?2 WHERE token_hash = ?1 AND last_seen_ms < ?2", token_hash,
                   now_ms);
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
