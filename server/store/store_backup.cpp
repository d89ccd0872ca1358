// The store's configuration backup (one JSON document) and whole-file copy (SQLite online backup).
#include <sqlite3.h>

#include <filesystem>
#include <map>
#include <set>

#include "core/common/bounded_json.hpp"
#include "core/marker/marker_ids.hpp"
#include "server/camera/camera_list.hpp"
#include "server/store/calibration_json.hpp"
#include "server/store/schema.hpp"
#include "server/store/store.hpp"
#include "server/store/store_internal.hpp"

namespace fima::server {
namespace {

using nlohmann::json;
using store_detail::checkText;
using store_detail::nowMs;

constexpr const char* kConfigFormat = "fima-config/1";

// NOLINTNEXTLINE(bugprone-exception-escape): json's destructor may allocate; bad_alloc there ends the process
struct RestoredCalibration {
    std::string name;
    json calibration;
    bool active = false;
    std::int64_t created_ms = 0;
    int camera = 1;
};

struct Restored {
    SettingMap settings;
    std::map<int, SettingMap> camera_settings; // cameras 2..kMaxCameras
    std::vector<RestoredCalibration> calibrations;
    std::vector<MarkerEntry> markers;
};

Expected<std::int64_t> optionalTime(const json& o, const char* key, const std::string& where, std::int64_t fallback) {
    const auto it = o.find(key);
    if (it == o.end()) return fallback;
    if (!it->is_number_integer() || it->get<std::int64_t>() < 0) {
        return invalidArgument(where + "." + key + ": expected milliseconds since 1970 (an integer >= 0)");
    }
    return it->get<std::int64_t>();
}

Expected<std::string> stringField(const json& o, const char* key, const std::string& where, bool required) {
    const auto it = o.find(key);
    if (it == o.end()) {
        if (required) return invalidArgument(where + ": \"" + key + "\" is missing");
        return std::string();
    }
    if (!it->is_string()) return invalidArgument(where + "." + key + ": expected a string");
    return it->get<std::string>();
}

// Everything in `doc` checked, before anything is written.
Expected<Restored> parseConfiguration(const json& doc) {
    if (!doc.is_object()) return invalidArgument("configuration: expected a JSON object");
    if (!doc.contains("format") || doc["format"] != kConfigFormat) {
        return invalidArgument(std::string("configuration: \"format\" must be \"") + kConfigFormat + "\"");
    }
    for (const char* part : {"settings", "calibrations", "markers"}) {
        if (!doc.contains(part)) return invalidArgument(std::string("configuration: \"") + part + "\" is missing");
    }
    Restored r;
    const json& settings = doc["settings"];
    if (!settings.is_object()) return invalidArgument("settings: expected an object of key: value");
    SettingMap effective = defaultSettings();
    for (const auto& [key, value] : settings.items()) {
        auto valid = validateSetting(key, value);
        if (!valid) return invalidArgument("settings: " + valid.error().message);
        effective[key] = *valid;
        r.settings.emplace(key, std::move(*valid));
    }
    if (auto s = validateSettings(effective); !s) return invalidArgument("settings: " + s.error().message);
    // Cameras 2-4's own values (schema v4; a backup from before has none).
    if (const auto it = doc.find("camera_settings"); it != doc.end()) {
        if (!it->is_object()) return invalidArgument("camera_settings: expected an object of camera: {key: value}");
        for (const auto& [number, values] : it->items()) {
            const std::string where = "camera_settings." + number;
            const int camera =
                number.size() == 1 && number[0] >= '2' && number[0] <= '0' + kMaxCameras ? number[0] - '0' : 0;
            if (camera == 0)
                return invalidArgument(where + ": cameras 2 to " + std::to_string(kMaxCameras) +
                                       " have their own settings");
            if (!values.is_object()) return invalidArgument(where + ": expected an object of key: value");
            SettingMap own = effective;
            for (const auto& [key, value] : values.items()) {
                auto valid = validateSetting(key, value);
                if (!valid) return invalidArgument(where + ": " + valid.error().message);
                if (!findSetting(key)->per_camera)
                    return invalidArgument(where + ": " + key + " is the reader's, not a camera's");
                own[key] = *valid;
                r.camera_settings[camera].emplace(key, std::move(*valid));
            }
            if (auto s = validateSettings(own); !s) return invalidArgument(where + ": " + s.error().message);
        }
    }

    const json& calibrations = doc["calibrations"];
    if (!calibrations.is_array()) return invalidArgument("calibrations: expected an array");
    std::map<int, int> active; // per camera
    for (std::size_t i = 0; i < calibrations.size(); ++i) {
        const std::string where = "calibrations[" + std::to_string(i) + "]";
        const json& c = calibrations[i];
        if (!c.is_object()) return invalidArgument(where + ": expected an object");
        RestoredCalibration rc;
        auto name = stringField(c, "name", where, true);
        if (!name) return name.error();
        rc.name = std::move(*name);
        if (rc.name.empty()) return invalidArgument(where + ".name: empty");
        if (auto s = checkText(where + ".name", rc.name, 100); !s) return s.error();
        if (!c.contains("calibration")) return invalidArgument(where + ": \"calibration\" is missing");
        if (auto s = validateCalibrationJson(c["calibration"]); !s)
            return invalidArgument(where + ": " + s.error().message);
        rc.calibration = c["calibration"];
        if (c.contains("active")) {
            if (!c["active"].is_boolean()) return invalidArgument(where + ".active: expected true or false");
            rc.active = c["active"].get<bool>();
        }
        if (c.contains("camera")) {
            if (!c["camera"].is_number_integer() || c["camera"].get<std::int64_t>() < 1 ||
                c["camera"].get<std::int64_t>() > kMaxCameras)
                return invalidArgument(where + ".camera: expected 1 to " + std::to_string(kMaxCameras));
            rc.camera = c["camera"].get<int>();
        }
        active[rc.camera] += rc.active ? 1 : 0;
        auto created = optionalTime(c, "created_ms", where, nowMs());
        if (!created) return created.error();
        rc.created_ms = *created;
        r.calibrations.push_back(std::move(rc));
    }
    for (const auto& [camera, n] : active) {
        if (n > 1)
            return invalidArgument("calibrations: " + std::to_string(n) + " of camera " + std::to_string(camera) +
                                   " are active; at most one of each camera may be");
    }

    const json& markers = doc["markers"];
    if (!markers.is_array()) return invalidArgument("markers: expected an array");
    std::set<std::string, std::less<>> seen;
    for (std::size_t i = 0; i < markers.size(); ++i) {
        const std::string where = "markers[" + std::to_string(i) + "]";
        const json& m = markers[i];
        if (!m.is_object()) return invalidArgument(where + ": expected an object");
        MarkerEntry e;
        auto payload = stringField(m, "payload", where, true);
        auto name = stringField(m, "name", where, false);
        auto note = stringField(m, "note", where, false);
        auto created = optionalTime(m, "created_ms", where, nowMs());
        if (!payload) return payload.error();
        if (!name) return name.error();
        if (!note) return note.error();
        if (!created) return created.error();
        e = {std::move(*payload), std::move(*name), std::move(*note), *created, *created};
        if (auto s = marker::validatePayload(e.payload); !s)
            return invalidArgument(where + ".payload: " + s.error().message);
        if (auto s = checkText(where + ".payload", e.payload, 255); !s) return s.error();
        if (auto s = checkText(where + ".name", e.name, 200); !s) return s.error();
        if (auto s = checkText(where + ".note", e.note, 2000, true); !s) return s.error();
        if (!seen.insert(e.payload).second)
            return invalidArgument(where + ": payload '" + e.payload + "' appears twice");
        r.markers.push_back(std::move(e));
    }
    return r;
}

} // namespace

Expected<json> Store::exportConfiguration() const {
    const std::lock_guard lock(mutex_);
    json doc{{"format", kConfigFormat}, {"schema_version", kSchemaVersion}, {"exported_ms", nowMs()}};
    json settings = json::object();
    auto st = db_.prepare("SELECT key, value FROM settings ORDER BY key");
    if (!st) return st.error();
    auto rows = st->forEachRow([&](const SqliteStatement& row) {
        auto valid = validateSetting(row.columnText(0), store_detail::parseStoredJson(row.columnText(1)));
        if (valid) settings[row.columnText(0)] = std::move(*valid); // unknown or invalid values stay behind
    });
    if (!rows) return rows.error();
    doc["settings"] = std::move(settings);
    json camera_settings = json::object();
    auto own = db_.prepare("SELECT camera, key, value FROM camera_settings ORDER BY camera, key");
    if (!own) return own.error();
    rows = own->forEachRow([&](const SqliteStatement& row) {
        auto valid = validateSetting(row.columnText(1), store_detail::parseStoredJson(row.columnText(2)));
        if (valid) camera_settings[std::to_string(row.columnInt(0))][row.columnText(1)] = std::move(*valid);
    });
    if (!rows) return rows.error();
    doc["camera_settings"] = std::move(camera_settings);
    auto calibrations = calibrationsLocked(std::nullopt);
    if (!calibrations) return calibrations.error();
    json cal = json::array();
    for (const auto& c : *calibrations) {
        cal.push_back({{"name", c.name},
                       {"camera", c.camera},
                       {"active", c.active},
                       {"created_ms", c.created_ms},
                       {"calibration", c.calibration}});
    }
    doc["calibrations"] = std::move(cal);
    auto markers = markersLocked();
    if (!markers) return markers.error();
    json reg = json::array();
    for (const auto& m : *markers)
        reg.push_back({{"payload", m.payload}, {"name", m.name}, {"note", m.note}, {"created_ms", m.created_ms}});
    doc["markers"] = std::move(reg);
    return doc;
}

Status Store::importConfiguration(const json& document) {
    if (auto s = refuseIfCannotWrite("restoring a configuration"); !s) return s;
    // The same limits as a body or file parsed from text: what is restored must be safe to dump.
    if (auto s = checkJsonLimits(document); !s) return invalidArgument("configuration: " + s.error().message);
    auto restored = parseConfiguration(document);
    if (!restored) return restored.error();
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    const auto fail = [](const Error& e) { return Error{e.code, "restore failed, nothing changed: " + e.message}; };
    if (auto s = db_.exec("DELETE FROM settings; DELETE FROM camera_settings; DELETE FROM calibrations; "
                          "DELETE FROM markers");
        !s)
        return fail(s.error());
    const std::int64_t now = nowMs();
    for (const auto& [key, value] : restored->settings) {
        if (auto s = db_.run("INSERT INTO settings (key, value, updated_ms) VALUES (?, ?, ?)", key, value.dump(), now);
            !s) {
            return fail(s.error());
        }
    }
    for (const auto& [camera, values] : restored->camera_settings) {
        for (const auto& [key, value] : values) {
            if (auto s = db_.run("INSERT INTO camera_settings (camera, key, value, updated_ms) VALUES (?, ?, ?, ?)",
                                 static_cast<std::int64_t>(camera), key, value.dump(), now);
                !s) {
                return fail(s.error());
            }
        }
    }
    for (const auto& c : restored->calibrations) {
        if (auto s = db_.run("INSERT INTO calibrations (name, calibration, active, created_ms, camera) "
                             "VALUES (?, ?, ?, ?, ?)",
                             c.name, c.calibration.dump(), c.active ? 1 : 0, c.created_ms,
                             static_cast<std::int64_t>(c.camera));
            !s) {
            return fail(s.error());
        }
    }
    for (const auto& m : restored->markers) {
        if (auto s = db_.run("INSERT INTO markers (payload, name, note, created_ms, updated_ms) VALUES (?, ?, ?, ?, ?)",
                             m.payload, m.name, m.note, m.created_ms, now);
            !s) {
            return fail(s.error());
        }
    }
    if (auto s = tx->commit(); !s) return fail(s.error());
    ++registry_generation_;
    return Done{};
}

Status Store::backupDatabase(const std::string& destination) const {
    namespace fs = std::filesystem;
    std::error_code ec;
    if (fs::weakly_canonical(destination, ec) == fs::weakly_canonical(path_, ec)) {
        return invalidArgument(destination + ": a backup cannot overwrite the store itself");
    }
    const std::string partial = destination + ".partial";
    fs::remove(partial, ec);
    {
        SqliteDatabase::OpenOptions o;
        auto copy = SqliteDatabase::open(partial, o);
        if (!copy) return copy.error();
        const std::lock_guard lock(mutex_);
        sqlite3_backup* backup = sqlite3_backup_init(copy->handle(), "main", db_.handle(), "main");
        if (backup == nullptr) return copy->error(sqlite3_extended_errcode(copy->handle()), "starting the backup");
        const int step = sqlite3_backup_step(backup, -1); // the whole file in one step, under the lock
        const int finish = sqlite3_backup_finish(backup);
        if (step != SQLITE_DONE || finish != SQLITE_OK) {
            const int rc = step != SQLITE_DONE ? step : finish;
            auto e = copy->error(rc, "copying the store");
            copy = SqliteDatabase();
            fs::remove(partial, ec);
            return e;
        }
    }
    fs::rename(partial, destination, ec);
    if (ec) {
        fs::remove(partial, ec);
        return ioError(destination + ": cannot put the backup in place: " + ec.message());
    }
    return Done{};
}

} // namespace fima::server
