#include "server/fleet/fleet_registry.hpp"

#include <chrono>
#include <map>
#include <utility>

#include "core/common/bounded_json.hpp"
#include "core/common/log_text.hpp"

namespace fima::fleet {
namespace {

using nlohmann::json;

// Distinct refused documents remembered, so that a broker re-sending one logs it once.
constexpr std::size_t kRefusedRemembered = 16;

std::int64_t nowMs() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

std::string kib(std::size_t bytes) { return std::to_string((bytes + 1023) / 1024) + " KiB"; }

// Within limits that hold before a DOM is built: the values bound the DOM a 1 MiB text can make
// (an entry is at most 9 values: the object, five fields, the ids and their two numbers).
JsonLimits documentLimits() {
    JsonLimits l;
    l.max_depth = kFleetRegistryMaxDepth;
    l.max_bytes = kFleetRegistryMaxBytes;
    l.max_values = 16 * kFleetRegistryMaxMarkers;
    l.max_string_bytes = kFleetRegistryMaxBytes;
    return l;
}

Expected<std::string> optionalString(const json& entry, const char* key, const std::string& where) {
    const auto it = entry.find(key);
    if (it == entry.end()) return std::string();
    if (!it->is_string()) return invalidArgument(where + "." + key + ": expected a string");
    return it->get<std::string>();
}

Expected<server::MarkerEntry> parseEntry(const json& m, const std::string& where) {
    if (!m.is_object()) return invalidArgument(where + ": expected an object {\"payload\", \"name\", \"note\"}");
    for (const auto& [field, value] : m.items()) {
        // What a backup's and GET /api/markers' entries carry besides: the store makes its own.
        if (field == "payload" || field == "name" || field == "note" || field == "created_ms" ||
            field == "updated_ms" || field == "ids")
            continue;
        return invalidArgument(where + ": unknown field '" + logText(field, 64) + "' (payload, name, note)");
    }
    const auto payload = m.find("payload");
    if (payload == m.end()) return invalidArgument(where + ": \"payload\" is missing");
    if (!payload->is_string()) return invalidArgument(where + ".payload: expected a string");
    server::MarkerEntry e;
    e.payload = payload->get<std::string>();
    auto name = optionalString(m, "name", where);
    if (!name) return name.error();
    auto note = optionalString(m, "note", where);
    if (!note) return note.error();
    e.name = std::move(*name);
    e.note = std::move(*note);
    // The store's own rules for a station (what adding one in the web UI checks).
    if (auto s = server::validateMarkerEntry(e); !s) {
        const bool payload_bad = s.error().message.starts_with("payload");
        return invalidArgument(where + "." + s.error().message +
                               (payload_bad ? "" : " (station '" + logText(e.payload, 64) + "')"));
    }
    return e;
}

} // namespace

Expected<FleetRegistryDocument> parseFleetRegistry(std::string_view text) {
    if (text.size() > kFleetRegistryMaxBytes) {
        return invalidArgument("the document is " + kib(text.size()) + ", more than the " +
                               kib(kFleetRegistryMaxBytes) + " a fleet registry may be");
    }
    auto parsed = parseBoundedJson(text, documentLimits());
    if (!parsed) return parsed.error();
    const json& doc = *parsed;
    if (!doc.is_object()) return invalidArgument("the document must be a JSON object with \"version\" and \"markers\"");
    if (const auto format = doc.find("format"); format != doc.end()) {
        const bool known = format->is_string() && (format->get<std::string>() == kFleetRegistryFormat ||
                                                   format->get<std::string>() == "fima-config/1");
        if (!known) {
            return invalidArgument(std::string("format: ") + logText(format->dump(), 64) +
                                   " is not a fleet registry (" + kFleetRegistryFormat +
                                   ", or a fima-config/1 backup with a \"version\")");
        }
    }
    FleetRegistryDocument out;
    const auto version = doc.find("version");
    if (version == doc.end())
        return invalidArgument("\"version\" is missing: the plant's name for this list, e.g. \"2024-05-01.1\"");
    if (!version->is_string()) return invalidArgument("version: expected a string");
    out.version = version->get<std::string>();
    if (out.version.empty()) return invalidArgument("version: empty");
    if (out.version.size() > kFleetRegistryMaxVersionBytes)
        return invalidArgument("version: longer than " + std::to_string(kFleetRegistryMaxVersionBytes) + " bytes");
    // A station name's rule (printable UTF-8): its error is "name: <why>".
    if (auto s = server::validateMarkerEntry({"version", out.version, ""}); !s)
        return invalidArgument("version" + s.error().message.substr(std::string_view("name").size()));
    const auto markers = doc.find("markers");
    if (markers == doc.end()) return invalidArgument("\"markers\" is missing: the stations, an array");
    if (!markers->is_array()) return invalidArgument("markers: expected an array of stations");
    if (markers->size() > kFleetRegistryMaxMarkers) {
        return invalidArgument("markers: " + std::to_string(markers->size()) + " stations, more than the " +
                               std::to_string(kFleetRegistryMaxMarkers) + " a fleet registry may hold");
    }
    out.markers.reserve(markers->size());
    std::map<std::string_view, std::size_t> seen; // payload -> its first index
    for (std::size_t i = 0; i < markers->size(); ++i) {
        const std::string where = "markers[" + std::to_string(i) + "]";
        auto entry = parseEntry((*markers)[i], where);
        if (!entry) return entry.error();
        out.markers.push_back(std::move(*entry));
    }
    for (std::size_t i = 0; i < out.markers.size(); ++i) {
        const auto [it, fresh] = seen.emplace(out.markers[i].payload, i);
        if (!fresh) {
            return invalidArgument("markers[" + std::to_string(i) + "]: payload '" +
                                   logText(out.markers[i].payload, 64) + "' appears twice (also markers[" +
                                   std::to_string(it->second) + "])");
        }
    }
    return out;
}

json fleetRegistryJson(const FleetRegistryDocument& doc) {
    json markers = json::array();
    for (const auto& m : doc.markers)
        markers.push_back({{"payload", m.payload}, {"name", m.name}, {"note", m.note}});
    return {{"format", kFleetRegistryFormat}, {"version", doc.version}, {"markers", std::move(markers)}};
}

// ---- FleetRegistrySync ----

struct FleetRegistrySync::Outcome {
    std::vector<std::pair<server::EventLevel, std::string>> events;
};

FleetRegistrySync::FleetRegistrySync(server::Store& store, std::string source, Log log)
    : store_(store), source_(std::move(source)), log_(std::move(log)) {
    if (auto record = store_.fleetRegistryRecord()) record_ = std::move(*record);
    // A store that cannot be read now has no record to show; the first document applied writes one.
}

bool FleetRegistrySync::managedLocked() const { return !store_.get(server::setting::kFleetRegistryTopic).empty(); }

bool FleetRegistrySync::storeMovedLocked() const {
    if (store_.registryGeneration() != generation_seen_) return true;
    auto version = store_.dataVersion();
    return !version || *version != data_version_seen_;
}

void FleetRegistrySync::refuseLocked(std::size_t hash, const std::string& why, Outcome& out) {
    ++refused_count_;
    last_error_ = why;
    last_error_ms_ = nowMs();
    for (const std::size_t h : refused_)
        if (h == hash) return; // logged already
    refused_.push_back(hash);
    if (refused_.size() > kRefusedRemembered) refused_.pop_front();
    out.events.emplace_back(server::EventLevel::Warning, "the fleet's registry from " + source_ +
                                                             " was refused, nothing changed: " + logText(why, 400));
}

Expected<server::RegistryReplaceReport> FleetRegistrySync::applyLocked(const FleetRegistryDocument& doc,
                                                                       std::string_view bytes, Outcome& out) {
    auto report = store_.replaceRegistry(doc.markers, server::FleetRegistryRecord{source_, doc.version, 0, 0});
    if (!report) {
        // The status says it without the store's path; the event log has the whole error.
        const server::StoreCondition c = store_.condition();
        last_error_ = "version '" + logText(doc.version, 64) + "' could not be applied: " +
                      (c.health != server::StoreHealth::Ok
                           ? c.problem
                           : std::string("the store refused the change (the event log says why)")) +
                      "; the registry is unchanged";
        last_error_ms_ = nowMs();
        if (report.error().message != last_failure_) {
            last_failure_ = report.error().message;
            out.events.emplace_back(server::EventLevel::Error, "the fleet's registry version '" +
                                                                   logText(doc.version, 64) + "' from " + source_ +
                                                                   " could not be applied: " + report.error().message);
        }
        return report.error();
    }
    last_failure_.clear();
    last_error_.clear();
    last_error_ms_ = 0;
    if (!last_good_ || &doc != &*last_good_) last_good_ = doc; // poll() applies last_good_ itself
    if (bytes.data() != last_good_bytes_.data()) last_good_bytes_.assign(bytes);
    generation_seen_ = store_.registryGeneration();
    auto version = store_.dataVersion();
    data_version_seen_ = version ? *version : -1;
    if (report->written) {
        if (auto record = store_.fleetRegistryRecord(); record && *record) record_ = std::move(*record);
        std::string what = std::to_string(doc.markers.size()) + " stations";
        if (report->registryChanged()) {
            what += " (" + std::to_string(report->added) + " added, " + std::to_string(report->removed) + " removed, " +
                    std::to_string(report->updated) + " changed)";
        } else {
            what += ", the registry as it was";
        }
        out.events.emplace_back(server::EventLevel::Info, "the fleet's registry version '" + logText(doc.version, 64) +
                                                              "' from " + source_ + " applied: " + what);
    }
    return report;
}

void FleetRegistrySync::onDocument(std::string_view payload) {
    Outcome out;
    {
        const std::lock_guard lock(mutex_);
        ++received_;
        if (!managedLocked()) {
            ++ignored_; // fleet.registry_topic cleared while running: the registry is the reader's own
        } else {
            const std::size_t hash = std::hash<std::string_view>{}(payload);
            if (last_good_ && payload == last_good_bytes_ && !storeMovedLocked()) {
                ++unchanged_; // the retained message again after a reconnect
                last_error_.clear();
            } else if (payload.empty()) {
                refuseLocked(hash,
                             "the topic holds no document (its retained message was cleared): the registry "
                             "applied last stays",
                             out);
            } else if (auto doc = parseFleetRegistry(payload); !doc) {
                refuseLocked(hash, doc.error().message, out);
            } else if (auto report = applyLocked(*doc, payload, out); !report) {
                ++failed_;
            } else {
                ++(report->written ? applied_ : unchanged_);
            }
        }
    }
    emit(out);
}

bool FleetRegistrySync::poll() {
    Outcome out;
    bool written = false;
    {
        const std::lock_guard lock(mutex_);
        if (!last_good_ || !storeMovedLocked() || !managedLocked()) return false;
        auto report = applyLocked(*last_good_, last_good_bytes_, out);
        written = report && report->written;
        if (written) ++reapplied_;
    }
    emit(out);
    return written;
}

json FleetRegistrySync::status() const {
    const std::lock_guard lock(mutex_);
    json j{{"source", source_}};
    j["version"] = record_ ? json(record_->version) : json(nullptr);
    j["applied_at"] = record_ ? json(server::utcTime(record_->applied_ms)) : json(nullptr);
    if (record_ && record_->source != source_) j["applied_from"] = record_->source;
    j["markers"] = record_ ? json(record_->markers) : json(nullptr);
    j["last_error"] = last_error_.empty() ? json(nullptr) : json(last_error_);
    j["last_error_at"] = last_error_.empty() ? json(nullptr) : json(server::utcTime(last_error_ms_));
    j["documents"] = {{"received", received_},     {"applied", applied_}, {"unchanged", unchanged_},
                      {"refused", refused_count_}, {"failed", failed_},   {"ignored", ignored_}};
    j["reapplied"] = reapplied_;
    return j;
}

void FleetRegistrySync::emit(const Outcome& out) const {
    for (const auto& [level, message] : out.events) {
        if (log_) {
            log_(level, "fleet", message);
            continue;
        }
        server::LogEvent e;
        e.time_ms = nowMs();
        e.level = level;
        e.source = "fleet";
        e.message = message;
        (void)store_.appendEvent(e); // a store that cannot take it has its own fault said
    }
}

} // namespace fima::fleet
