// The store's event log: append, filter, retention, export.
#include <cctype>
#include <ctime>
#include <variant>

#include "core/common/csv.hpp"
#include "server/store/store.hpp"
#include "server/store/store_internal.hpp"

namespace fima::server {
namespace {

using nlohmann::json;
using store_detail::checkText;

constexpr std::int64_t kMsPerDay = 86'400'000;

// Every event older than `retention_days` before `now_ms`, by its time alone.
EventAgeLimit ageBefore(std::int64_t now_ms, int retention_days) {
    EventAgeLimit age;
    age.before_ms = now_ms - retention_days * kMsPerDay;
    return age;
}

// The WHERE clause of `f` (its cursors with `with_cursors`) and the values of its parameters, in
// order. Only the conditions the filter has are in it, so that SQLite can take each as a range of
// events_by_time (or events_by_source_time): an "?1 IS NULL OR ..." condition would make it scan
// from the newest event to the cursor, which keyset paging is there to avoid.
struct EventWhere {
    std::string sql;
    std::vector<std::variant<std::int64_t, std::string>> values;
};

EventWhere eventWhere(const EventFilter& f, bool with_cursors) {
    EventWhere w;
    const auto add = [&w](const char* condition) {
        w.sql += (w.sql.empty() ? " WHERE " : " AND ") + std::string(condition);
    };
    if (f.from_ms) {
        add("time_ms >= ?");
        w.values.emplace_back(*f.from_ms);
    }
    if (f.to_ms) {
        add("time_ms <= ?");
        w.values.emplace_back(*f.to_ms);
    }
    if (f.min_level != EventLevel::Debug) {
        add("level >= ?");
        w.values.emplace_back(static_cast<std::int64_t>(f.min_level));
    }
    if (!f.source.empty()) {
        add("source = ?");
        w.values.emplace_back(f.source);
    }
    if (!f.text.empty()) {
        // SQLite's lower() folds ASCII letters only; the text is folded the same way here.
        std::string folded = f.text;
        for (char& c : folded)
            c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        add("(instr(lower(message), ?) > 0 OR instr(lower(source), ?) > 0)");
        w.values.emplace_back(folded);
        w.values.emplace_back(folded);
    }
    if (with_cursors && f.before) {
        add("(time_ms, id) < (?, ?)");
        w.values.emplace_back(f.before->time_ms);
        w.values.emplace_back(f.before->id);
    }
    if (with_cursors && f.after) {
        add("(time_ms, id) > (?, ?)");
        w.values.emplace_back(f.after->time_ms);
        w.values.emplace_back(f.after->id);
    }
    return w;
}

Status bindWhere(SqliteStatement& st, const EventWhere& w) {
    int index = 0;
    for (const auto& v : w.values) {
        auto s = std::visit([&](const auto& value) { return st.bind(++index, value); }, v);
        if (!s) return s;
    }
    return Done{};
}

} // namespace

std::string utcTime(std::int64_t ms) {
    const auto seconds = static_cast<std::time_t>(ms / 1000);
    std::tm tm{};
    gmtime_r(&seconds, &tm);
    char buffer[40];
    const auto n = std::strftime(buffer, sizeof buffer, "%Y-%m-%dT%H:%M:%S", &tm);
    char millis[8];
    std::snprintf(millis, sizeof millis, ".%03dZ", static_cast<int>(((ms % 1000) + 1000) % 1000));
    return std::string(buffer, n) + millis;
}

const char* eventLevelName(EventLevel level) {
    switch (level) {
    case EventLevel::Debug:
        return "debug";
    case EventLevel::Info:
        return "info";
    case EventLevel::Warning:
        return "warning";
    case EventLevel::Error:
        return "error";
    }
    return "?";
}

std::optional<EventLevel> parseEventLevel(std::string_view name) {
    for (const EventLevel l : {EventLevel::Debug, EventLevel::Info, EventLevel::Warning, EventLevel::Error}) {
        if (name == eventLevelName(l)) return l;
    }
    return std::nullopt;
}

Status Store::appendEvent(const LogEvent& event) { return appendEvents({event}); }

Status Store::appendEvents(const std::vector<LogEvent>& events) {
    if (auto s = refuseIfCannotWrite("writing to the event log"); !s) return s;
    for (const LogEvent& e : events) {
        if (e.source.empty() || e.message.empty()) return invalidArgument("event: empty source or message");
        if (auto s = checkText("event source", e.source, 64); !s) return s;
        if (auto s = checkText("event message", e.message, 4000, true); !s) return s;
        if (static_cast<int>(e.level) < 0 || static_cast<int>(e.level) > 3) return invalidArgument("event: bad level");
    }
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    auto st = db_.prepare("INSERT INTO events (time_ms, level, source, message, data) VALUES (?, ?, ?, ?, ?)");
    if (!st) return st.error();
    for (const LogEvent& e : events) {
        std::optional<std::string> data;
        if (e.data) data = e.data->dump(-1, ' ', false, json::error_handler_t::replace);
        st->reset();
        if (auto s = st->bindAll(e.time_ms, static_cast<int>(e.level), e.source, e.message, data); !s) return s;
        if (auto s = st->run(); !s) return s;
    }
    return tx->commit();
}

Expected<std::vector<LogEvent>> Store::eventsLocked(const EventFilter& f) const {
    if (f.limit < 1 || f.limit > 1'000'000) return invalidArgument("event filter: limit must be 1 to 1000000");
    const EventWhere where = eventWhere(f, true);
    auto st = db_.prepare("SELECT id, time_ms, level, source, message, data FROM events" + where.sql +
                          (f.oldest_first ? " ORDER BY time_ms ASC, id ASC" : " ORDER BY time_ms DESC, id DESC") +
                          " LIMIT ?");
    if (!st) return st.error();
    if (auto s = bindWhere(*st, where); !s) return s.error();
    if (auto s = st->bind(static_cast<int>(where.values.size()) + 1, f.limit); !s) return s.error();
    std::vector<LogEvent> out;
    auto rows = st->forEachRow([&](const SqliteStatement& row) {
        LogEvent e;
        e.id = row.columnInt(0);
        e.time_ms = row.columnInt(1);
        e.level = static_cast<EventLevel>(row.columnInt(2));
        e.source = row.columnText(3);
        e.message = row.columnText(4);
        if (auto data = row.columnOptionalText(5)) e.data = store_detail::parseStoredJson(*data);
        out.push_back(std::move(e));
    });
    if (!rows) return rows.error();
    return out;
}

Expected<std::vector<LogEvent>> Store::events(const EventFilter& filter) const {
    const std::lock_guard lock(mutex_);
    return eventsLocked(filter);
}

Expected<std::int64_t> Store::countEvents(const EventFilter& filter) const {
    const EventWhere where = eventWhere(filter, false);
    const std::lock_guard lock(mutex_);
    auto st = db_.prepare("SELECT count(*) FROM events" + where.sql);
    if (!st) return st.error();
    if (auto s = bindWhere(*st, where); !s) return s.error();
    auto row = st->step();
    if (!row) return row.error();
    return st->columnInt(0);
}

Expected<RetentionReport> Store::pruneLocked(const EventAgeLimit& age, std::int64_t max_rows) {
    if (max_rows < 1) return invalidArgument("event retention: rows must be >= 1");
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    RetentionReport report;
    // By age: earlier runs' events by their time, this run's by id; never the newest (ids go on from it).
    if (auto s = db_.run("DELETE FROM events WHERE id < (SELECT max(id) FROM events) AND "
                         "((id <= ?1 AND time_ms < ?2) OR (id > ?1 AND id <= ?3))",
                         age.earlier_last_id, age.before_ms, age.run_aged_last_id);
        !s) {
        return s.error();
    }
    report.deleted_by_age = db_.changes();
    // The newest max_rows stay: delete what lies beyond them in the order of appending (ids), which
    // no clock step reorders.
    if (auto s = db_.run("DELETE FROM events WHERE id <= (SELECT id FROM events ORDER BY id DESC LIMIT 1 OFFSET ?)",
                         max_rows);
        !s) {
        return s.error();
    }
    report.deleted_by_count = db_.changes();
    if (auto s = tx->commit(); !s) return s.error();
    return report;
}

Expected<RetentionReport> Store::pruneEvents(std::int64_t now_ms, int retention_days, std::int64_t max_rows) {
    if (retention_days < 1) return invalidArgument("event retention: days must be >= 1");
    return pruneEvents(ageBefore(now_ms, retention_days), max_rows);
}

Expected<RetentionReport> Store::pruneEvents(const EventAgeLimit& age, std::int64_t max_rows) {
    if (auto s = refuseIfCannotWrite("pruning the event log"); !s) return s.error();
    const std::lock_guard lock(mutex_);
    return pruneLocked(age, max_rows);
}

Expected<RetentionReport> Store::pruneEvents(std::int64_t now_ms) {
    if (auto s = refuseIfCannotWrite("pruning the event log"); !s) return s.error();
    const std::lock_guard lock(mutex_);
    auto values = settingsLocked();
    if (!values) return values.error();
    return pruneLocked(ageBefore(now_ms, static_cast<int>(valueIn(*values, setting::kLogRetentionDays))),
                       valueIn(*values, setting::kLogMaxRows));
}

Expected<EventLogEnd> Store::eventLogEnd() const {
    const std::lock_guard lock(mutex_);
    auto st = db_.prepare("SELECT coalesce(max(id), 0), coalesce(max(time_ms), 0) FROM events");
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    return EventLogEnd{st->columnInt(0), st->columnInt(1)};
}

Expected<std::string> Store::exportEvents(const EventFilter& filter, EventExportFormat format) const {
    auto list = events(filter);
    if (!list) return list.error();
    std::string out;
    if (format == EventExportFormat::Csv) out = "id,time_ms,time_utc,level,source,message,data\r\n";
    for (const LogEvent& e : *list) {
        if (format == EventExportFormat::JsonLines) {
            json j{{"id", e.id},
                   {"time_ms", e.time_ms},
                   {"time_utc", utcTime(e.time_ms)},
                   {"level", eventLevelName(e.level)},
                   {"source", e.source},
                   {"message", e.message}};
            if (e.data) j["data"] = *e.data;
            out += j.dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
        } else {
            out += std::to_string(e.id) + "," + std::to_string(e.time_ms) + "," + utcTime(e.time_ms) + "," +
                   eventLevelName(e.level) + "," + csvField(e.source) + "," + csvField(e.message) + "," +
                   csvField(e.data ? e.data->dump(-1, ' ', false, json::error_handler_t::replace) : "") + "\r\n";
        }
    }
    return out;
}

} // namespace fima::server
