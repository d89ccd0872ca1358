// The store's camera calibrations and marker registry.
#include <set>
#include <utility>

#include "core/common/bounded_json.hpp"
#include "core/common/csv.hpp"
#include "core/marker/marker_ids.hpp"
#include "server/camera/camera_list.hpp"
#include "server/store/calibration_json.hpp"
#include "server/store/store.hpp"
#include "server/store/store_internal.hpp"

namespace fima::server {
namespace {

using nlohmann::json;
using store_detail::checkText;
using store_detail::nowMs;

constexpr std::size_t kMaxPayloadBytes = 255;

Status checkCalibrationName(std::string_view name) {
    if (name.empty()) return invalidArgument("calibration name: empty");
    return checkText("calibration name", name, 100);
}

Status checkMarker(const MarkerEntry& e) { return validateMarkerEntry(e); }

} // namespace

Status validateMarkerEntry(const MarkerEntry& e) {
    if (auto s = marker::validatePayload(e.payload); !s) return invalidArgument("payload: " + s.error().message);
    if (auto s = checkText("payload", e.payload, kMaxPayloadBytes); !s) return s;
    if (auto s = checkText("name", e.name, 200); !s) return s;
    return checkText("note", e.note, 2000, true);
}

// ---- calibrations ----

Expected<std::vector<CalibrationRecord>> Store::calibrationsLocked(std::optional<std::int64_t> id) const {
    auto st = db_.prepare("SELECT id, name, calibration, active, created_ms, camera FROM calibrations "
                          "WHERE ?1 IS NULL OR id = ?1 ORDER BY id",
                          id);
    if (!st) return st.error();
    std::vector<CalibrationRecord> out;
    auto rows = st->forEachRow([&](const SqliteStatement& row) {
        out.push_back({row.columnInt(0), row.columnText(1), store_detail::parseStoredJson(row.columnText(2)),
                       row.columnInt(3) != 0, row.columnInt(4), static_cast<int>(row.columnInt(5))});
    });
    if (!rows) return rows.error();
    return out;
}

Expected<std::vector<CalibrationRecord>> Store::calibrations() const {
    const std::lock_guard lock(mutex_);
    return calibrationsLocked(std::nullopt);
}

Expected<CalibrationRecord> Store::calibration(std::int64_t id) const {
    const std::lock_guard lock(mutex_);
    auto list = calibrationsLocked(id);
    if (!list) return list.error();
    if (list->empty()) return invalidArgument("no calibration with id " + std::to_string(id));
    return std::move(list->front());
}

Expected<std::optional<CalibrationRecord>> Store::activeCalibration(int camera) const {
    if (camera < 1 || camera > kMaxCameras)
        return invalidArgument("camera " + std::to_string(camera) + ": cameras are numbered 1 to " +
                               std::to_string(kMaxCameras));
    auto list = calibrations();
    if (!list) return list.error();
    for (auto& c : *list) {
        if (c.active && c.camera == camera) return std::optional<CalibrationRecord>(std::move(c));
    }
    return std::optional<CalibrationRecord>();
}

Expected<std::int64_t> Store::addCalibration(std::string_view name, const json& calibration, bool activate,
                                             int camera) {
    if (camera < 1 || camera > kMaxCameras)
        return invalidArgument("camera " + std::to_string(camera) + ": cameras are numbered 1 to " +
                               std::to_string(kMaxCameras));
    if (auto s = refuseIfCannotWrite("adding a calibration"); !s) return s.error();
    if (auto s = checkCalibrationName(name); !s) return s.error();
    // Whoever built it, what is stored must be safe to dump when it is read back.
    if (auto s = checkJsonLimits(calibration); !s) return invalidArgument("calibration: " + s.error().message);
    if (auto s = validateCalibrationJson(calibration); !s) return s.error();
    const std::lock_guard lock(mutex_);
    auto exists = db_.queryInt("SELECT count(*) FROM calibrations WHERE name = ?", name);
    if (!exists) return exists.error();
    if (*exists > 0) return invalidArgument("calibration name '" + std::string(name) + "' is taken: choose another");
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    if (activate) {
        if (auto s = db_.run("UPDATE calibrations SET active = 0 WHERE active = 1 AND camera = ?",
                             static_cast<std::int64_t>(camera));
            !s)
            return s.error();
    }
    if (auto s =
            db_.run("INSERT INTO calibrations (name, calibration, active, created_ms, camera) VALUES (?, ?, ?, ?, ?)",
                    name, calibration.dump(), activate ? 1 : 0, nowMs(), static_cast<std::int64_t>(camera));
        !s) {
        return s.error();
    }
    const std::int64_t id = db_.lastInsertRowid();
    if (auto s = tx->commit(); !s) return s.error();
    return id;
}

Expected<std::int64_t> Store::addCalibrationText(std::string_view name, std::string_view text, bool activate,
                                                 int camera) {
    auto parsed = parseBoundedJson(text);
    if (!parsed) {
        const std::string& why = parsed.error().message;
        return invalidArgument("calibration: " + (isJsonLimitError(why) ? why : "the file is not JSON (" + why + ")"));
    }
    return addCalibration(name, *parsed, activate, camera);
}

Status Store::activateCalibration(std::int64_t id) {
    if (auto s = refuseIfCannotWrite("activating a calibration"); !s) return s;
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    // The others of its camera give way.
    if (auto s = db_.run("UPDATE calibrations SET active = 0 WHERE active = 1 AND id <> ?1 AND "
                         "camera = (SELECT camera FROM calibrations WHERE id = ?1)",
                         id);
        !s)
        return s;
    if (auto s = db_.run("UPDATE calibrations SET active = 1 WHERE id = ?", id); !s) return s;
    if (db_.changes() == 0) return invalidArgument("no calibration with id " + std::to_string(id));
    return tx->commit();
}

Status Store::deleteCalibration(std::int64_t id) {
    if (auto s = refuseIfCannotWrite("deleting a calibration"); !s) return s;
    const std::lock_guard lock(mutex_);
    auto active = db_.queryInt("SELECT count(*) FROM calibrations WHERE id = ? AND active = 1", id);
    if (!active) return active.error();
    if (*active > 0) {
        return invalidArgument("calibration " + std::to_string(id) + " is the active one: activate another first");
    }
    if (auto s = db_.run("DELETE FROM calibrations WHERE id = ?", id); !s) return s;
    if (db_.changes() == 0) return invalidArgument("no calibration with id " + std::to_string(id));
    return Done{};
}

// ---- marker registry ----

Expected<std::vector<MarkerEntry>> Store::markersLocked() const {
    auto st = db_.prepare("SELECT payload, name, note, created_ms, updated_ms FROM markers ORDER BY payload");
    if (!st) return st.error();
    std::vector<MarkerEntry> out;
    auto rows = st->forEachRow([&](const SqliteStatement& row) {
        out.push_back({row.columnText(0), row.columnText(1), row.columnText(2), row.columnInt(3), row.columnInt(4)});
    });
    if (!rows) return rows.error();
    return out;
}

Expected<std::int64_t> Store::dataVersion() const {
    const std::lock_guard lock(mutex_);
    return db_.queryInt("PRAGMA data_version");
}

Expected<std::vector<MarkerEntry>> Store::markers() const {
    const std::lock_guard lock(mutex_);
    return markersLocked();
}

Expected<std::optional<MarkerEntry>> Store::marker(std::string_view payload) const {
    const std::lock_guard lock(mutex_);
    auto st = db_.prepare("SELECT payload, name, note, created_ms, updated_ms FROM markers WHERE payload = ?", payload);
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    if (!*row) return std::optional<MarkerEntry>();
    return std::optional<MarkerEntry>(
        MarkerEntry{st->columnText(0), st->columnText(1), st->columnText(2), st->columnInt(3), st->columnInt(4)});
}

Status Store::addMarker(const MarkerEntry& entry) {
    if (auto s = refuseIfCannotWrite("adding a station"); !s) return s;
    if (auto s = checkMarker(entry); !s) return s;
    const std::lock_guard lock(mutex_);
    auto exists = db_.queryInt("SELECT count(*) FROM markers WHERE payload = ?", entry.payload);
    if (!exists) return exists.error();
    if (*exists > 0) return invalidArgument("payload '" + entry.payload + "' is already registered");
    const std::int64_t now = nowMs();
    auto s = db_.run("INSERT INTO markers (payload, name, note, created_ms, updated_ms) VALUES (?, ?, ?, ?, ?)",
                     entry.payload, entry.name, entry.note, now, now);
    if (s) ++registry_generation_;
    return s;
}

Status Store::updateMarker(const MarkerEntry& entry) {
    if (auto s = refuseIfCannotWrite("changing a station"); !s) return s;
    if (auto s = checkMarker(entry); !s) return s;
    const std::lock_guard lock(mutex_);
    if (auto s = db_.run("UPDATE markers SET name = ?, note = ?, updated_ms = ? WHERE payload = ?", entry.name,
                         entry.note, nowMs(), entry.payload);
        !s) {
        return s;
    }
    if (db_.changes() == 0) return invalidArgument("payload '" + entry.payload + "' is not registered");
    ++registry_generation_;
    return Done{};
}

Status Store::deleteMarker(std::string_view payload) {
    if (auto s = refuseIfCannotWrite("deleting a station"); !s) return s;
    const std::lock_guard lock(mutex_);
    if (auto s = db_.run("DELETE FROM markers WHERE payload = ?", payload); !s) return s;
    if (db_.changes() == 0) return invalidArgument("payload '" + std::string(payload) + "' is not registered");
    ++registry_generation_;
    return Done{};
}

Expected<MarkerImportReport> Store::importMarkersCsv(std::string_view csv, bool update_existing) {
    if (auto s = refuseIfCannotWrite("importing stations"); !s) return s.error();
    auto rows = parseCsv(csv);
    if (!rows) return invalidArgument("CSV: " + rows.error().message);
    std::vector<std::pair<int, MarkerEntry>> entries;
    std::set<std::string, std::less<>> seen;
    for (std::size_t i = 0; i < rows->size(); ++i) {
        const CsvRow& row = (*rows)[i];
        const std::string where = "line " + std::to_string(row.line) + ": ";
        if (i == 0 && !row.fields.empty() && row.fields[0] == "payload") continue; // the header
        if (row.fields.size() > 3) {
            return invalidArgument(where + std::to_string(row.fields.size()) +
                                   " fields; expected payload[,name[,note]]");
        }
        MarkerEntry e;
        e.payload = row.fields[0];
        if (row.fields.size() > 1) e.name = row.fields[1];
        if (row.fields.size() > 2) e.note = row.fields[2];
        if (auto s = checkMarker(e); !s) return invalidArgument(where + s.error().message);
        if (!seen.insert(e.payload).second) {
            return invalidArgument(where + "payload '" + e.payload + "' appears twice in the file");
        }
        entries.emplace_back(row.line, std::move(e));
    }
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    MarkerImportReport report;
    const std::int64_t now = nowMs();
    for (const auto& [line, e] : entries) {
        auto exists = db_.queryInt("SELECT count(*) FROM markers WHERE payload = ?", e.payload);
        if (!exists) return exists.error();
        if (*exists > 0 && !update_existing) {
            return invalidArgument("line " + std::to_string(line) + ": payload '" + e.payload +
                                   "' is already registered (import with updating allowed to change it)");
        }
        if (*exists > 0) {
            if (auto s = db_.run("UPDATE markers SET name = ?, note = ?, updated_ms = ? WHERE payload = ?", e.name,
                                 e.note, now, e.payload);
                !s) {
                return s.error();
            }
            ++report.updated;
        } else {
            if (auto s = db_.run("INSERT INTO markers (payload, name, note, created_ms, updated_ms) "
                                 "VALUES (?, ?, ?, ?, ?)",
                                 e.payload, e.name, e.note, now, now);
                !s) {
                return s.error();
            }
            ++report.added;
        }
    }
    if (auto s = tx->commit(); !s) return s.error();
    ++registry_generation_;
    return report;
}

Expected<MarkerIdIndex> Store::markerIdIndex(int id_count) const {
    auto list = markers();
    if (!list) return list.error();
    std::vector<std::string> payloads;
    payloads.reserve(list->size());
    for (auto& e : *list)
        payloads.push_back(std::move(e.payload));
    return MarkerIdIndex::build(std::move(payloads), id_count);
}

Expected<std::vector<std::string>> Store::payloadsForIds(IdPair ids, int id_count) const {
    auto index = markerIdIndex(id_count);
    if (!index) return index.error();
    return index->lookup(ids);
}

Expected<std::vector<IdPairCollision>> Store::idCollisions(int id_count) const {
    auto index = markerIdIndex(id_count);
    if (!index) return index.error();
    return index->collisions();
}

} // namespace fima::server
