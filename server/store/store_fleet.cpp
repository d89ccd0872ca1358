// The store's registry replaced whole by a fleet's document, and the record of what was applied
// (schema v6, table fleet_registry; docs/fleet.md "Fleet registry").
#include <map>
#include <set>

#include "server/store/store.hpp"
#include "server/store/store_internal.hpp"

namespace fima::server {
namespace {

using store_detail::checkText;
using store_detail::nowMs;

constexpr std::size_t kMaxSourceBytes = 300;
constexpr std::size_t kMaxVersionBytes = 64;

// What turns the registry `current` into `wanted` (both by payload).
struct RegistryDiff {
    std::vector<const MarkerEntry*> add;    // in wanted, not in current
    std::vector<const MarkerEntry*> update; // in both, another name or note
    std::vector<std::string> remove;        // in current, not in wanted
};

RegistryDiff diffRegistry(const std::vector<MarkerEntry>& current, const std::vector<MarkerEntry>& wanted) {
    std::map<std::string_view, const MarkerEntry*> now;
    for (const auto& e : current)
        now.emplace(e.payload, &e);
    RegistryDiff d;
    std::set<std::string_view> kept;
    for (const auto& e : wanted) {
        const auto it = now.find(e.payload);
        if (it == now.end()) {
            d.add.push_back(&e);
            continue;
        }
        kept.insert(e.payload);
        if (it->second->name != e.name || it->second->note != e.note) d.update.push_back(&e);
    }
    for (const auto& e : current)
        if (!kept.contains(e.payload)) d.remove.push_back(e.payload);
    return d;
}

bool sameRecord(const std::optional<FleetRegistryRecord>& stored, const FleetRegistryRecord& applied,
                std::size_t markers) {
    return stored && stored->source == applied.source && stored->version == applied.version &&
           stored->markers == static_cast<std::int64_t>(markers);
}

} // namespace

Expected<std::optional<FleetRegistryRecord>> Store::fleetRecordLocked() const {
    auto st = db_.prepare("SELECT source, version, applied_ms, markers FROM fleet_registry WHERE id = 1");
    if (!st) return st.error();
    auto row = st->step();
    if (!row) return row.error();
    if (!*row) return std::optional<FleetRegistryRecord>();
    return std::optional<FleetRegistryRecord>(
        FleetRegistryRecord{st->columnText(0), st->columnText(1), st->columnInt(2), st->columnInt(3)});
}

Expected<std::optional<FleetRegistryRecord>> Store::fleetRegistryRecord() const {
    const std::lock_guard lock(mutex_);
    return fleetRecordLocked();
}

Expected<RegistryReplaceReport> Store::replaceRegistry(const std::vector<MarkerEntry>& markers,
                                                       const FleetRegistryRecord& applied) {
    if (applied.version.empty()) return invalidArgument("version: empty");
    if (auto s = checkText("version", applied.version, kMaxVersionBytes); !s) return s.error();
    if (auto s = checkText("source", applied.source, kMaxSourceBytes); !s) return s.error();
    std::set<std::string_view> seen;
    for (std::size_t i = 0; i < markers.size(); ++i) {
        const std::string where = "markers[" + std::to_string(i) + "]";
        if (auto s = validateMarkerEntry(markers[i]); !s) return invalidArgument(where + "." + s.error().message);
        if (!seen.insert(markers[i].payload).second)
            return invalidArgument(where + ": payload '" + markers[i].payload + "' appears twice");
    }
    // A document delivered again (a broker's retained message after each reconnect) costs one
    // read: nothing is written when the registry and the record already say what it says.
    {
        const std::lock_guard lock(mutex_);
        auto current = markersLocked();
        if (!current) return current.error();
        auto record = fleetRecordLocked();
        if (!record) return record.error();
        const RegistryDiff d = diffRegistry(*current, markers);
        if (d.add.empty() && d.update.empty() && d.remove.empty() && sameRecord(*record, applied, markers.size()))
            return RegistryReplaceReport{};
    }
    if (auto s = refuseIfCannotWrite("applying the fleet's registry"); !s) return s.error();
    const std::lock_guard lock(mutex_);
    auto tx = SqliteTransaction::begin(db_);
    if (!tx) return tx.error();
    // Again inside the transaction: another process may have written between the two looks.
    auto current = markersLocked();
    if (!current) return current.error();
    const RegistryDiff d = diffRegistry(*current, markers);
    const std::int64_t now = nowMs();
    for (const auto& payload : d.remove) {
        if (auto s = db_.run("DELETE FROM markers WHERE payload = ?", payload); !s) return s.error();
    }
    for (const MarkerEntry* e : d.update) {
        if (auto s = db_.run("UPDATE markers SET name = ?, note = ?, updated_ms = ? WHERE payload = ?", e->name,
                             e->note, now, e->payload);
            !s)
            return s.error();
    }
    for (const MarkerEntry* e : d.add) {
        if (auto s = db_.run("INSERT INTO markers (payload, name, note, created_ms, updated_ms) VALUES (?, ?, ?, ?, ?)",
                             e->payload, e->name, e->note, now, now);
            !s)
            return s.error();
    }
    if (auto s = db_.run("INSERT INTO fleet_registry (id, source, version, applied_ms, markers) VALUES (1, ?, ?, ?, ?) "
                         "ON CONFLICT (id) DO UPDATE SET source = excluded.source, version = excluded.version, "
                         "applied_ms = excluded.applied_ms, markers = excluded.markers",
                         applied.source, applied.version, now, static_cast<std::int64_t>(markers.size()));
        !s)
        return s.error();
    if (auto s = tx->commit(); !s) return s.error();
    RegistryReplaceReport report{static_cast<int>(d.add.size()), static_cast<int>(d.remove.size()),
                                 static_cast<int>(d.update.size()), true};
    if (report.registryChanged()) ++registry_generation_;
    return report;
}

} // namespace fima::server
