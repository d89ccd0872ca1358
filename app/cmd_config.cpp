#include "app/cmd_config.hpp"

#include <pwd.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <numeric>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/cli_support.hpp"
#include "app/cli_text.hpp"
#include "core/calib/calibration.hpp"
#include "core/common/bounded_json.hpp"
#include "core/common/csv.hpp"
#include "core/common/log_text.hpp"
#include "core/marker/marker_ids.hpp"
#include "server/camera/camera_list.hpp"
#include "server/store/calibration_json.hpp"
#include "server/store/settings.hpp"
#include "server/store/store.hpp"

namespace fima::app {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using server::Store;

constexpr const char* kAppliesAtStart = "a running fima serve applies it at its next start";

struct ConfigArgs {
    std::string db = "fima.db";
    bool json = false;
    bool csv = false;
    std::string key;
    std::string value;
    std::string file; // calibration add, markers import, import, backup
    std::string name;
    std::string note;
    std::string payload;
    std::int64_t id = 0;
    bool activate = false;
    bool update = false;
    bool force = false;
    std::string level = "debug";
    std::string since;
    std::string source;
    std::string format = "text";
    int limit = 100;
    bool oldest_first = false;
    int camera = 1; // list, get, set, reset, calibration add/list: whose (docs/store.md "Several cameras")
};

// ---- errors and opening the store ----

// Prints the error and returns its exit code: 2 for input refused (by the store's rules or this
// command's: nothing was changed), 1 for a file or database that could not be read or written.
int fail(const Error& e) {
    printError(e.message);
    return e.code == Error::Code::InvalidArgument ? kExitUsage : kExitFailure;
}

Error withContext(const std::string& context, const Error& e) { return {e.code, context + ": " + e.message}; }

enum class Access {
    Read,   // read-only; a store that does not exist is an error, and none is created
    Change, // read-write; the store must exist (there is nothing to change in one that does not)
    Create, // read-write; created when missing, as fima serve does, and removed again if the change is refused
};

std::string folderOf(const std::string& path) {
    const fs::path p(path);
    return p.has_parent_path() ? p.parent_path().string() : std::string(".");
}

Expected<std::unique_ptr<Store>> openStore(const std::string& path, Access access) {
    std::error_code ec;
    if (fs::is_directory(path, ec)) return ioError(path + ": a folder, not a store file");
    if (access != Access::Create && !fs::exists(path, ec)) {
        if (!fs::is_directory(folderOf(path), ec)) {
            return ioError("no store at " + path + ": the folder " + folderOf(path) + " does not exist");
        }
        return ioError("no store at " + path + " (fima serve creates it, and so do fima config set and import)");
    }
    server::StoreOptions options;
    options.read_only = access == Access::Read;
    return Store::open(path, options);
}

// Runs `body` on the store at a.db; returns its exit code. A store this call created is removed
// again when `body` fails, so that a refused change leaves nothing behind.
template <typename Body>
int withStore(const ConfigArgs& a, Access access, Body&& body) {
    std::error_code ec;
    const bool existed = fs::exists(a.db, ec);
    auto store = openStore(a.db, access);
    if (!store) return fail(store.error());
    const int code = std::forward<Body>(body)(**store);
    if (code != kExitOk && !existed) {
        store->reset(); // closes the database before its files go
        for (const char* suffix : {"", "-wal", "-shm", "-journal"})
            fs::remove(a.db + suffix, ec);
    }
    return code;
}

// ---- the audit trail ----

// Who runs this command: the OS user's name (the effective user id's), for the event log.
std::string osUser() {
    const uid_t uid = geteuid();
    passwd entry{};
    passwd* found = nullptr;
    std::vector<char> buffer(16384);
    if (getpwuid_r(uid, &entry, buffer.data(), buffer.size(), &found) == 0 && found != nullptr &&
        found->pw_name != nullptr) {
        return found->pw_name;
    }
    return "uid " + std::to_string(uid);
}

// One event (source "config", level info) for a change this command made: who (the OS user) and
// what; its time is when. Kept whatever log.level says (the audit trail is not the service's
// chatter; docs/store.md §5). A change made whose event cannot be written is still made (and said
// so on stderr). Never a secret: settings, calibrations and markers hold none; outside text escaped.
void audit(Store& store, const std::string& what) {
    server::LogEvent e;
    e.time_ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
            .count();
    e.level = server::EventLevel::Info;
    e.source = "config";
    e.message = logText("'" + osUser() + "' " + what + " (fima config)", 1024);
    if (auto s = store.appendEvent(e); !s)
        printWarning("the change is made, but the event log did not take it: " + s.error().message);
}

// ---- text output ----

// A setting's value as a person reads it: strings bare, anything else as JSON.
// A value as the table shows it: strings bare, but an empty one as "" (so no column is blank).
std::string shown(const json& v) {
    if (!v.is_string()) return v.dump();
    const auto& text = v.get_ref<const std::string&>();
    return text.empty() ? "\"\"" : text;
}

// ---- settings ----

std::size_t editDistance(std::string_view a, std::string_view b) {
    std::vector<std::size_t> row(b.size() + 1);
    std::iota(row.begin(), row.end(), std::size_t{0});
    for (std::size_t i = 1; i <= a.size(); ++i) {
        std::size_t diagonal = row[0];
        row[0] = i;
        for (std::size_t j = 1; j <= b.size(); ++j) {
            const std::size_t above = row[j];
            row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
            diagonal = above;
        }
    }
    return row[b.size()];
}

// The spec of `key`. An unknown key is refused with the store's message, and the keys that may
// have been meant: a few letters off, or holding what was typed.
Expected<const server::SettingSpec*> knownSetting(const std::string& key) {
    if (const server::SettingSpec* spec = server::findSetting(key)) return spec;
    std::vector<std::string> close;
    for (const auto& spec : server::settingSpecs()) {
        const bool holds = key.size() >= 3 && spec.key.find(key) != std::string::npos;
        if (holds || editDistance(key, spec.key) <= 2 + key.size() / 8) close.push_back(spec.key);
    }
    std::string message = server::validateSetting(key, json()).error().message;
    if (!close.empty()) {
        if (close.size() > 5) close.resize(5);
        const std::string last = close.back();
        close.pop_back();
        message += "; did you mean " + (close.empty() ? last : joined(close, ", ") + " or " + last) + "?";
    }
    return invalidArgument(message);
}

// VALUE as the setting's type: text for strings and enums; JSON for numbers, true/false and JSON
// settings. Text that is not JSON goes to the store as a string, so that its rule refuses it in
// its own words ("not an integer"); JSON beyond the limits (nested deeper than 64) is refused.
Expected<json> settingValue(const server::SettingSpec& spec, const std::string& text) {
    if (spec.type == server::SettingType::String || spec.type == server::SettingType::Enum) return json(text);
    auto parsed = parseBoundedJson(text);
    if (parsed) return std::move(*parsed);
    if (isJsonLimitError(parsed.error().message)) return invalidArgument(spec.key + ": " + parsed.error().message);
    return json(text);
}

int runList(const ConfigArgs& a) {
    return withStore(a, Access::Read, [&](const Store& store) {
        auto list = store.listSettings(a.camera);
        if (!list) return fail(list.error());
        const auto toJson = [](const server::SettingState& s) {
            json o{{"key", s.spec->key},
                   {"label", s.spec->label},
                   {"group", server::settingGroupLabel(server::settingGroup(s.spec->key))},
                   {"applies", server::settingApplyName(s.spec->apply)},
                   {"type", server::settingTypeName(s.spec->type)},
                   {"value", s.value},
                   {"default", s.spec->default_value},
                   {"set", !s.is_default},
                   {"unit", s.spec->unit},
                   {"rule", server::describeRule(*s.spec)},
                   {"description", s.spec->description}};
            if (!s.is_default) o["updated_utc"] = server::utcTime(s.updated_ms);
            if (!s.problem.empty()) o["problem"] = s.problem;
            return o;
        };
        const auto toRow = [](const server::SettingState& s) {
            const char* set = !s.problem.empty() ? "invalid" : s.is_default ? "-" : "yes";
            return std::vector<std::string>{s.spec->key,
                                            s.spec->label,
                                            cell(shown(s.value), 24),
                                            cell(shown(s.spec->default_value), 24),
                                            set,
                                            s.spec->unit,
                                            server::settingApplyName(s.spec->apply),
                                            s.spec->description};
        };
        printItems(a.json, *list, {"KEY", "LABEL", "VALUE", "DEFAULT", "SET", "UNIT", "APPLIES", "DESCRIPTION"}, toJson,
                   toRow, "");
        if (!a.json) {
            for (const auto& s : *list) {
                if (!s.problem.empty()) printWarning(s.spec->key + ": " + s.problem);
            }
        }
        return kExitOk;
    });
}

// The settings by group, a line each: key, label, unit, when a change applies (fima config set --help).
std::string settingsHelp() {
    std::string out = "Settings (fima config list shows values, rules and descriptions):";
    std::string_view group;
    for (const auto& spec : server::settingSpecs()) {
        if (server::settingGroup(spec.key) != group) {
            group = server::settingGroup(spec.key);
            out += "\n  " + std::string(server::settingGroupLabel(group)) + ":";
        }
        std::string line = "\n    " + spec.key;
        line.resize(std::max<std::size_t>(line.size() + 1, 35), ' ');
        line += spec.label + (spec.unit.empty() ? "" : " (" + spec.unit + ")");
        if (spec.apply == server::SettingApply::Live) line += "; live in the web UI";
        out += line;
    }
    return out;
}

int runGet(const ConfigArgs& a) {
    auto spec = knownSetting(a.key);
    if (!spec) return fail(spec.error());
    return withStore(a, Access::Read, [&](const Store& store) {
        auto value = store.setting(a.key, a.camera);
        if (!value) return fail(value.error());
        std::cout << (a.json ? value->dump() : shown(*value)) << '\n';
        return kExitOk;
    });
}

int runSet(const ConfigArgs& a) {
    auto spec = knownSetting(a.key);
    if (!spec) return fail(spec.error());
    const auto value = settingValue(**spec, a.value);
    if (!value) return fail(value.error());
    return withStore(a, Access::Create, [&](Store& store) {
        auto before = store.setting(a.key, a.camera);
        if (!before) return fail(before.error());
        if (auto s = store.setSetting(a.key, *value, a.camera); !s) return fail(s.error());
        auto after = store.setting(a.key, a.camera);
        if (!after) return fail(after.error());
        audit(store, "set " + std::string(a.camera > 1 ? "camera " + std::to_string(a.camera) + " " : "") + a.key +
                         " = " + cell(shown(*after), 200) + " (was " + cell(shown(*before), 200) + ")");
        std::cout << a.key << " = " << shown(*after) << " (was " << shown(*before) << "); " << kAppliesAtStart << '\n';
        return kExitOk;
    });
}

int runReset(const ConfigArgs& a) {
    auto spec = knownSetting(a.key);
    if (!spec) return fail(spec.error());
    return withStore(a, Access::Change, [&](Store& store) {
        auto before = store.setting(a.key, a.camera);
        if (!before) return fail(before.error());
        if (auto s = store.resetSetting(a.key, a.camera); !s) return fail(s.error());
        audit(store, "reset " + std::string(a.camera > 1 ? "camera " + std::to_string(a.camera) + " " : "") + a.key +
                         " to its default");
        std::cout << a.key << " = " << shown((*spec)->default_value) << ", the default (was " << shown(*before) << "); "
                  << kAppliesAtStart << '\n';
        return kExitOk;
    });
}

// ---- calibrations ----

// "1280x720 px, fx 1000.0, rms 0.210 px", or why the stored calibration cannot be used.
std::string calibrationSummary(const json& calibration) {
    return server::describe(server::summarizeCalibration(calibration));
}

int runCalibrationList(const ConfigArgs& a) {
    return withStore(a, Access::Read, [&](const Store& store) {
        auto list = store.calibrations();
        if (!list) return fail(list.error());
        const auto toJson = [](const server::CalibrationRecord& c) {
            return json{{"id", c.id},
                        {"name", c.name},
                        {"camera", c.camera},
                        {"active", c.active},
                        {"created_utc", server::utcTime(c.created_ms)},
                        {"summary", calibrationSummary(c.calibration)}};
        };
        const auto toRow = [](const server::CalibrationRecord& c) {
            return std::vector<std::string>{std::to_string(c.id),          std::to_string(c.camera),
                                            c.active ? "*" : "",           c.name,
                                            server::utcTime(c.created_ms), calibrationSummary(c.calibration)};
        };
        printItems(a.json, *list, {"ID", "CAMERA", "ACTIVE", "NAME", "ADDED", "CALIBRATION"}, toJson, toRow,
                   "no calibrations in " + a.db + " (fima config calibration add FILE)");
        return kExitOk;
    });
}

int runCalibrationAdd(const ConfigArgs& a) {
    auto text = readTextFile(a.file);
    if (!text) return fail(text.error());
    // The same reader as fima serve's: a file stored here is one the reader can use.
    if (auto parsed = calib::parseCalibration(*text); !parsed) {
        return fail(withContext(a.file, invalidArgument(parsed.error().message)));
    }
    const std::string name = a.name.empty() ? fs::path(a.file).stem().string() : a.name;
    return withStore(a, Access::Create, [&](Store& store) {
        auto id = store.addCalibrationText(name, *text, a.activate, a.camera);
        if (!id) return fail(id.error());
        audit(store, "added calibration " + std::to_string(*id) + " '" + name + "'" +
                         (a.camera > 1 ? " of camera " + std::to_string(a.camera) : std::string()) +
                         (a.activate ? " as the active one" : ""));
        auto record = store.calibration(*id);
        if (!record) return fail(record.error());
        std::cout << "added calibration " << *id << " '" << name << "': " << calibrationSummary(record->calibration)
                  << '\n';
        if (a.activate) {
            std::cout << "calibration " << *id << " is the active one; " << kAppliesAtStart << '\n';
        } else {
            std::cout << "make it the active one with: fima config calibration activate " << *id << '\n';
        }
        return kExitOk;
    });
}

int runCalibrationActivate(const ConfigArgs& a) {
    return withStore(a, Access::Change, [&](Store& store) {
        if (auto s = store.activateCalibration(a.id); !s) return fail(s.error());
        auto record = store.calibration(a.id);
        if (!record) return fail(record.error());
        audit(store, "activated calibration " + std::to_string(a.id) + " '" + record->name + "'");
        std::cout << "calibration " << a.id << " '" << record->name << "' is the active one; " << kAppliesAtStart
                  << '\n';
        return kExitOk;
    });
}

int runCalibrationRemove(const ConfigArgs& a) {
    return withStore(a, Access::Change, [&](Store& store) {
        auto record = store.calibration(a.id);
        if (!record) return fail(record.error());
        if (auto s = store.deleteCalibration(a.id); !s) return fail(s.error());
        audit(store, "removed calibration " + std::to_string(a.id) + " '" + record->name + "'");
        std::cout << "removed calibration " << a.id << " '" << record->name << "'\n";
        return kExitOk;
    });
}

void printCalibration(const server::CalibrationRecord& r) {
    std::cout << "calibration " << r.id << " '" << r.name << "'" << (r.active ? " (active)" : "") << ", added "
              << server::utcTime(r.created_ms) << '\n';
    auto c = calib::calibrationFromJson(r.calibration);
    if (!c) {
        std::cout << "  unusable: " << c.error().message << '\n';
        return;
    }
    std::cout << "  image " << c->image_size.width << "x" << c->image_size.height << " px, RMS reprojection error "
              << fixed(c->rms_px, 3) << " px\n";
    std::cout << "  fx " << fixed(c->fx(), 2) << " px, fy " << fixed(c->fy(), 2) << " px, cx " << fixed(c->cx(), 2)
              << " px, cy " << fixed(c->cy(), 2) << " px\n";
    static constexpr const char* kNames[] = {"k1", "k2", "p1", "p2", "k3"};
    std::cout << "  distortion";
    for (std::size_t i = 0; i < c->distortion.size(); ++i)
        std::cout << ' ' << (i < 5 ? std::string(kNames[i]) + " " : "") << fixed(c->distortion[i], 5);
    std::cout << '\n';
    if (!c->board.empty()) std::cout << "  board " << c->board << '\n';
}

int runCalibrationShow(const ConfigArgs& a) {
    return withStore(a, Access::Read, [&](const Store& store) {
        auto record = store.calibration(a.id);
        if (!record) return fail(record.error());
        if (a.json) {
            printJson(record->calibration);
        } else {
            printCalibration(*record);
        }
        return kExitOk;
    });
}

// ---- marker registry ----

struct Collisions {
    int id_count = 0;
    std::vector<server::IdPairCollision> pairs;
};

Expected<Collisions> collisionsOf(const Store& store) {
    auto k = store.setting(server::setting::kDetectorIdCount);
    if (!k) return k.error();
    Collisions c;
    c.id_count = static_cast<int>(*k);
    auto pairs = store.idCollisions(c.id_count);
    if (!pairs) return pairs.error();
    c.pairs = std::move(*pairs);
    return c;
}

std::string idsText(const server::IdPair& ids) {
    return std::to_string(ids.top_right) + "/" + std::to_string(ids.bottom_left);
}

// Warns on stderr about every id pair that registered stations share.
void warnAboutCollisions(const Store& store) {
    auto found = collisionsOf(store);
    if (!found) {
        printWarning("cannot check the registry for id collisions: " + found.error().message);
        return;
    }
    for (const auto& c : found->pairs) {
        printWarning("stations " + joined(c.payloads, ", ") + " share the ArUco ids " + idsText(c.ids) +
                     " (K = " + std::to_string(found->id_count) +
                     "): they cannot be told apart by their ids alone (fima config markers collisions)");
    }
}

int runMarkersList(const ConfigArgs& a) {
    if (a.csv && a.json) return fail(invalidArgument("give --csv or --json, not both"));
    return withStore(a, Access::Read, [&](const Store& store) {
        auto list = store.markers();
        if (!list) return fail(list.error());
        auto k = store.setting(server::setting::kDetectorIdCount);
        if (!k) return fail(k.error());
        if (a.csv) {
            std::cout << "payload,name,note\n";
            for (const auto& m : *list)
                std::cout << csvField(m.payload) << ',' << csvField(m.name) << ',' << csvField(m.note) << '\n';
            return kExitOk;
        }
        const auto idsOf = [&](const server::MarkerEntry& m) {
            const auto ids = marker::markerIds(m.payload, static_cast<int>(*k));
            return server::IdPair{ids ? ids->top_right : -1, ids ? ids->bottom_left : -1};
        };
        const auto toJson = [&](const server::MarkerEntry& m) {
            const server::IdPair ids = idsOf(m);
            return json{{"payload", m.payload},
                        {"name", m.name},
                        {"note", m.note},
                        {"ids", {{"top_right", ids.top_right}, {"bottom_left", ids.bottom_left}}},
                        {"updated_utc", server::utcTime(m.updated_ms)}};
        };
        const auto toRow = [&](const server::MarkerEntry& m) {
            return std::vector<std::string>{cell(m.payload), idsText(idsOf(m)), cell(m.name), cell(m.note)};
        };
        printItems(a.json, *list, {"PAYLOAD", "IDS", "NAME", "NOTE"}, toJson, toRow,
                   "no stations registered in " + a.db + " (fima config markers add or import)");
        return kExitOk;
    });
}

int runMarkersAdd(const ConfigArgs& a) {
    return withStore(a, Access::Create, [&](Store& store) {
        server::MarkerEntry entry;
        entry.payload = a.payload;
        entry.name = a.name;
        entry.note = a.note;
        if (auto s = store.addMarker(entry); !s) return fail(s.error());
        audit(store, "registered marker '" + a.payload + "'");
        std::cout << "registered '" << a.payload << "'\n";
        warnAboutCollisions(store);
        return kExitOk;
    });
}

int runMarkersRemove(const ConfigArgs& a) {
    return withStore(a, Access::Change, [&](Store& store) {
        if (auto s = store.deleteMarker(a.payload); !s) return fail(s.error());
        audit(store, "removed marker '" + a.payload + "'");
        std::cout << "removed '" << a.payload << "'\n";
        return kExitOk;
    });
}

int runMarkersImport(const ConfigArgs& a) {
    auto text = readTextFile(a.file);
    if (!text) return fail(text.error());
    return withStore(a, Access::Create, [&](Store& store) {
        auto report = store.importMarkersCsv(*text, a.update);
        if (!report)
            return fail(withContext(a.file, {report.error().code, report.error().message + ": nothing imported"}));
        audit(store, "imported markers from " + fs::path(a.file).filename().string() + ": " +
                         std::to_string(report->added) + " added, " + std::to_string(report->updated) + " updated");
        std::cout << "imported " << a.file << ": " << report->added << " added, " << report->updated
                  << " updated, 0 refused\n";
        warnAboutCollisions(store);
        return kExitOk;
    });
}

int runMarkersCollisions(const ConfigArgs& a) {
    return withStore(a, Access::Read, [&](const Store& store) {
        auto found = collisionsOf(store);
        if (!found) return fail(found.error());
        if (a.json) {
            json pairs = json::array();
            for (const auto& c : found->pairs) {
                pairs.push_back({{"ids", {{"top_right", c.ids.top_right}, {"bottom_left", c.ids.bottom_left}}},
                                 {"payloads", c.payloads}});
            }
            printJson({{"id_count", found->id_count}, {"collisions", pairs}});
        } else if (found->pairs.empty()) {
            std::cout << "no id collisions (K = " << found->id_count
                      << "): every registered station has ArUco ids of its own\n";
        } else {
            std::cout << found->pairs.size() << " id pair" << (found->pairs.size() == 1 ? " is" : "s are")
                      << " shared (K = " << found->id_count
                      << "): these stations cannot be told apart by their ArUco ids alone\n";
            std::vector<std::vector<std::string>> rows{{"IDS", "PAYLOADS"}};
            for (const auto& c : found->pairs)
                rows.push_back({idsText(c.ids), joined(c.payloads, ", ")});
            printTable(rows, "");
        }
        return found->pairs.empty() ? kExitOk : kExitFailure;
    });
}

// ---- event log ----

constexpr int kMaxEventLimit = 1000000; // EventFilter::limit

int runEvents(const ConfigArgs& a) {
    server::EventFilter filter;
    filter.limit = a.limit;
    filter.source = a.source;
    filter.oldest_first = a.oldest_first;
    if (auto level = server::parseEventLevel(a.level)) filter.min_level = *level;
    if (!a.since.empty()) {
        auto since = parseTime(a.since);
        if (!since) return fail(withContext("--since", since.error()));
        filter.from_ms = *since;
    }
    return withStore(a, Access::Read, [&](const Store& store) {
        // One event more than asked tells whether the limit cut the list.
        server::EventFilter probe = filter;
        probe.limit = std::min(a.limit + 1, kMaxEventLimit);
        auto list = store.events(probe);
        if (!list) return fail(list.error());
        const bool cut = static_cast<int>(list->size()) > a.limit;
        if (cut) list->resize(static_cast<std::size_t>(a.limit));
        if (a.format == "text") {
            std::vector<std::vector<std::string>> rows{{"TIME (UTC)", "LEVEL", "SOURCE", "MESSAGE"}};
            for (const auto& e : *list) {
                std::string message = e.message;
                if (e.data) message += " " + e.data->dump(-1, ' ', false, json::error_handler_t::replace);
                rows.push_back(
                    {server::utcTime(e.time_ms), server::eventLevelName(e.level), e.source, cell(message, 400)});
            }
            printTable(rows, "no events");
        } else {
            auto text = store.exportEvents(filter, a.format == "csv" ? server::EventExportFormat::Csv
                                                                     : server::EventExportFormat::JsonLines);
            if (!text) return fail(text.error());
            std::cout << *text;
        }
        if (cut) {
            printWarning("showing " + std::string(a.oldest_first ? "the oldest " : "the newest ") +
                         std::to_string(a.limit) + " events only: --limit N for more");
        }
        return kExitOk;
    });
}

// ---- configuration export and import, backups ----

int runExport(const ConfigArgs& a) {
    return withStore(a, Access::Read, [&](const Store& store) {
        auto doc = store.exportConfiguration();
        if (!doc) return fail(doc.error());
        printJson(*doc);
        return kExitOk;
    });
}

int runImport(const ConfigArgs& a) {
    auto text = readTextFile(a.file);
    if (!text) return fail(text.error());
    // Within the JSON limits (nested at most 64 deep, 16 MiB, 1 Mi values) before anything is built.
    auto parsed = parseBoundedJson(*text);
    if (!parsed) {
        const std::string& why = parsed.error().message;
        return fail(invalidArgument(a.file + ": " + (isJsonLimitError(why) ? why : "not JSON (" + why + ")")));
    }
    const json& doc = *parsed;
    return withStore(a, Access::Create, [&](Store& store) {
        if (auto s = store.importConfiguration(doc); !s) return fail(withContext(a.file, s.error()));
        audit(store, "restored the configuration backup " + fs::path(a.file).filename().string() +
                         " (settings, calibrations and markers replaced)");
        const auto count = [&](const char* part) { return std::to_string(doc[part].size()); };
        std::cout << "restored " << a.file << " into " << a.db << ": " << count("settings") << " settings, "
                  << count("calibrations") << " calibrations, " << count("markers")
                  << " stations (replacing what it held); " << kAppliesAtStart << '\n';
        return kExitOk;
    });
}

int runBackup(const ConfigArgs& a) {
    std::error_code ec;
    if (!fs::is_directory(folderOf(a.file), ec)) {
        return fail(ioError(a.file + ": cannot write the backup: the folder " + folderOf(a.file) + " does not exist"));
    }
    if (fs::exists(a.file, ec) && !a.force) {
        return fail(invalidArgument(a.file + " exists: choose another name, or --force to replace it"));
    }
    return withStore(a, Access::Read, [&](const Store& store) {
        if (auto s = store.backupDatabase(a.file); !s) return fail(s.error());
        std::cout << "backed up " << a.db << " to " << a.file << " (" << fs::file_size(a.file, ec) << " bytes)\n";
        return kExitOk;
    });
}

} // namespace

void addConfigCommand(CLI::App& app, int& exit_code) {
    auto a = std::make_shared<ConfigArgs>();
    auto* config = app.add_subcommand("config", "Administer the store: settings, calibrations, marker registry, "
                                                "event log, configuration export/import, backups");
    config->require_subcommand(1);
    config->footer("Every subcommand takes --db FILE (default fima.db, as fima serve). Reads never create a store; "
                   "changes create it when missing.\n"
                   "A running fima serve reads its settings and the active calibration at start: changes apply at "
                   "its next start.\n"
                   "Exit codes: 0 done; 1 a file or the store could not be read or written (missing, damaged, "
                   "read-only, no such folder), or `markers collisions` found some; 2 input refused (unknown key, "
                   "bad value, bad file or option): nothing was changed.\n"
                   "docs/store.md, \"Command line: fima config\", has examples.");
    // A subcommand of `parent` that runs `run` on the shared arguments.
    const auto command = [&](CLI::App* parent, const char* name, const char* what, int (*run)(const ConfigArgs&)) {
        auto* cmd = parent->add_subcommand(name, what);
        cmd->add_option("--db", a->db, "The store (SQLite file)")->capture_default_str();
        cmd->callback([a, run, &exit_code] { exit_code = run(*a); });
        return cmd;
    };
    const auto group = [&](const char* name, const char* what) {
        auto* cmd = config->add_subcommand(name, what);
        cmd->require_subcommand(1);
        return cmd;
    };

    // --camera K: camera K's own values (camera.*, light.*, docking.geometry); the others are the reader's.
    const auto camera_option = [&](CLI::App* cmd) {
        cmd->add_option("--camera", a->camera,
                        "Camera K's value (1.." + std::to_string(server::kMaxCameras) +
                            "; each camera has its own camera.*, light.* and docking.geometry)")
            ->check(CLI::Range(1, server::kMaxCameras))
            ->capture_default_str();
    };
    auto* list = command(config, "list", "Every setting: key, value, default, whether set, unit, description", runList);
    list->add_flag("--json", a->json, "As JSON (an array of objects)");
    camera_option(list);
    auto* get = command(config, "get", "Print one setting's value (the default when it is not set)", runGet);
    camera_option(get);
    get->add_option("key", a->key, "Setting key (fima config list shows them)")->required();
    get->add_flag("--json", a->json, "As JSON (strings quoted)");
    auto* set = command(config, "set", "Validate and store one setting", runSet);
    camera_option(set);
    set->add_option("key", a->key, "Setting key")->required();
    set->add_option("value", a->value, "Value as the setting's type: 30, 2.5, true/false, text; JSON for JSON settings")
        ->required();
    set->footer("A value the setting's rule refuses is not stored (exit code 2). A running fima serve reads its "
                "settings at start: the change applies at its next start (the web UI applies those marked live at "
                "once).\n\n" +
                settingsHelp());
    auto* reset = command(config, "reset", "Forget one setting's stored value: its default applies again", runReset);
    camera_option(reset);
    reset->add_option("key", a->key, "Setting key")->required();
    reset->footer("A running fima serve reads its settings at start: the change applies at its next start.");

    auto* calibration = group("calibration", "Camera calibrations (fima-calibration/1 files from fima calibrate)");
    command(calibration, "list", "Every stored calibration; * marks the active one", runCalibrationList)
        ->add_flag("--json", a->json, "As JSON");
    auto* add = command(calibration, "add", "Store a calibration file written by fima calibrate", runCalibrationAdd);
    add->add_option("file", a->file, "Calibration file (JSON, fima-calibration/1)")->required();
    add->add_option("--name", a->name, "Name to store it under (default: the file name without .json)");
    add->add_flag("--activate", a->activate, "Make it the camera's active calibration");
    add->add_option("--camera", a->camera, "The camera it is of (1..4); each camera has its own active one")
        ->check(CLI::Range(1, server::kMaxCameras))
        ->capture_default_str();
    auto* activate =
        command(calibration, "activate", "Make a calibration the active one (pose uses it)", runCalibrationActivate);
    activate->add_option("id", a->id, "Calibration id (calibration list shows them)")->required();
    activate->footer("A running fima serve reads the active calibration at start: the change applies at its next "
                     "start.");
    command(calibration, "remove", "Delete a calibration (not the active one)", runCalibrationRemove)
        ->add_option("id", a->id, "Calibration id")
        ->required();
    auto* show = command(calibration, "show", "Print a calibration: intrinsics, distortion, RMS", runCalibrationShow);
    show->add_option("id", a->id, "Calibration id")->required();
    show->add_flag("--json", a->json, "The stored file itself (fima detect --calib reads it)");

    auto* markers = group("markers", "The marker registry: the plant's stations");
    auto* mlist = command(markers, "list", "Every registered station with its ArUco ids", runMarkersList);
    mlist->add_flag("--csv", a->csv, "As CSV payload,name,note (markers import reads it back)");
    mlist->add_flag("--json", a->json, "As JSON");
    auto* madd = command(markers, "add", "Register one station", runMarkersAdd);
    madd->add_option("payload", a->payload, "The station's DAH payload")->required();
    madd->add_option("--name", a->name, "The station's name for people");
    madd->add_option("--note", a->note, "Free text");
    command(markers, "remove", "Remove one station from the registry", runMarkersRemove)
        ->add_option("payload", a->payload, "The station's DAH payload")
        ->required();
    auto* import_csv = command(markers, "import", "Import stations from CSV rows payload[,name[,note]], all or nothing",
                               runMarkersImport);
    import_csv->add_option("csv", a->file, "CSV file (an optional header payload,name,note)")->required();
    import_csv->add_flag("--update", a->update, "Change the name and note of stations already registered");
    import_csv->footer("The first bad row is reported by its line and nothing is imported (exit code 2). Stations "
                       "that share ArUco ids are warned about after the import.");
    auto* collisions =
        command(markers, "collisions", "Stations whose two ArUco ids collide: they cannot be told apart by ids alone",
                runMarkersCollisions);
    collisions->add_flag("--json", a->json, "As JSON");
    collisions->footer("Uses the id count K of the setting detector.id_count. Exit codes: 0 none; 1 some.");

    auto* events = command(config, "events", "The event log, newest first", runEvents);
    events->add_option("--level", a->level, "Least level shown")
        ->check(CLI::IsMember({"debug", "info", "warning", "error"}))
        ->capture_default_str();
    events->add_option("--since", a->since,
                       "From this time: ISO 8601 (2024-05-01T12:00:00Z; UTC unless an offset "
                       "is given) or milliseconds since 1970");
    events->add_option("--source", a->source, "Only this source (camera, modbus, service, ...)");
    events->add_option("--limit", a->limit, "At most this many events")
        ->check(CLI::Range(1, kMaxEventLimit))
        ->capture_default_str();
    events->add_flag("--oldest-first", a->oldest_first, "The oldest events first (and the oldest N with --limit)");
    events->add_option("--format", a->format, "text, csv or jsonl (one JSON object a line)")
        ->check(CLI::IsMember({"text", "csv", "jsonl"}))
        ->capture_default_str();

    command(config, "export", "Print the configuration (settings, calibrations, registry) as JSON", runExport);
    command(config, "import", "Replace the configuration by an exported one (all or nothing)", runImport)
        ->add_option("file", a->file, "A configuration file written by fima config export (fima-config/1)")
        ->required();
    auto* backup = command(config, "backup", "Copy the whole store file (events and counters too)", runBackup);
    backup->add_option("dest", a->file, "Where to write the copy")->required();
    backup->add_flag("--force", a->force, "Replace DEST if it exists");
}

} // namespace fima::app
