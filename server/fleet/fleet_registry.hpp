// One marker registry for a plant's fleet of readers (docs/fleet.md "Fleet registry"): the plant
// edits one list, publishes it as a retained document (an MQTT topic: fleet.registry_topic), and
// each reader makes its store's registry that list. The RegistryWatcher (server/service/) then
// hands it to the detector as it does any change of the registry (server::Store::registryGeneration).
//
// The document (format "fima-fleet-registry/1"; a configuration backup or a GET /api/markers
// answer with a "version" added is one too, its "markers" taken and the rest ignored):
//   {"format": "fima-fleet-registry/1", "version": "2024-05-01.2",
//    "markers": [{"payload": "ST-001", "name": "Press line 3, bay 1", "note": ""}, ...]}
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "server/store/store.hpp"

namespace fima::fleet {

inline constexpr const char* kFleetRegistryFormat = "fima-fleet-registry/1";
// The limits a document is held to before anything is built from it.
inline constexpr std::size_t kFleetRegistryMaxBytes = std::size_t{1} << 20; // 1 MiB, as the MQTT payload cap
inline constexpr int kFleetRegistryMaxDepth = 8; // a backup's settings and calibrations nest 6 deep
inline constexpr std::size_t kFleetRegistryMaxMarkers = 10000;
inline constexpr std::size_t kFleetRegistryMaxVersionBytes = 64;

// NOLINTNEXTLINE(bugprone-exception-escape): the vector's destructor frees strings only
struct FleetRegistryDocument {
    std::string version;                      // the plant's name for this list, 1 to 64 bytes
    std::vector<server::MarkerEntry> markers; // in the document's order; created_ms and updated_ms 0
};

// The document `text` when it keeps every rule; else the first rule it breaks, in words that name
// the entry and the field ("markers[3].payload: not valid UTF-8", "markers[7]: payload 'ST-1'
// appears twice (also markers[2])"), never a path or SQL. Checked in this order, each before any
// work the next needs: the size (at most 1 MiB), the JSON within core/common/bounded_json.hpp's
// limits (at most 8 deep), an object with a "format" (optional: fima-fleet-registry/1 or a
// fima-config/1 backup), a "version" (a string of 1 to 64 printable bytes) and "markers" (an array
// of at most 10 000), then each entry as the store's registry takes it (validateMarkerEntry:
// payload required, name and note optional strings; created_ms, updated_ms and ids ignored, any
// other field refused) and no payload twice.
// Thread-safety: pure function; reentrant.
[[nodiscard]] Expected<FleetRegistryDocument> parseFleetRegistry(std::string_view text);

// `doc` as the document's JSON (fima-fleet-registry/1), which parseFleetRegistry takes back.
// Thread-safety: pure function; reentrant.
[[nodiscard]] nlohmann::json fleetRegistryJson(const FleetRegistryDocument& doc);

// Keeps a store's marker registry the fleet's: each document delivered (the topic's retained
// message, again after every reconnect) is parsed and, when its stations or version differ from
// what the store holds, applied in one transaction (Store::replaceRegistry). A document delivered
// again costs nothing: the same bytes as the one applied last, while the store's registry has not
// moved, are not even parsed; the same content is one read and no write. A document that fails its
// rules changes nothing, and is logged (a warning, source "fleet") once per distinct document, not
// at every delivery. While fleet.registry_topic is empty (cleared while the reader runs), documents
// are counted and ignored: the registry is the reader's own again.
//
// Threads: onDocument() on the MQTT client's network thread, poll() and status() on any. Each call
// takes the object's mutex for its whole work, on the caller's thread: parsing at most 1 MiB (a few
// ms) and one SQLite transaction (a few ms, one fsync; longer only while the store is held by a
// whole-file backup). Nothing is queued: a document's work ends before the next is read.
// Thread-safety: thread-safe (one mutex). The log callback is called without that mutex held.
class FleetRegistrySync {
  public:
    // An event for the log: level, source ("fleet") and message. Empty: appended to the store.
    using Log = std::function<void(server::EventLevel, const std::string& source, const std::string& message)>;

    // `source`: where documents come from, for status and the record ("mqtt topic
    // fima/fleet/registry"; at most 300 bytes). Reads the record of the version applied last,
    // so that status() says it before any document arrives (a reader started without its broker).
    FleetRegistrySync(server::Store& store, std::string source, Log log = {});
    FleetRegistrySync(const FleetRegistrySync&) = delete;
    FleetRegistrySync& operator=(const FleetRegistrySync&) = delete;
    ~FleetRegistrySync() = default;

    // A document delivered (`payload` is only read during the call). An empty payload (a retained
    // message cleared on the broker) is refused as a document is: the registry applied last stays.
    void onDocument(std::string_view payload);
    // The fleet's list wins: when the store's registry moved since the last document was applied
    // (a restore, `fima config markers` from another process), that document is applied again.
    // Returns whether the registry was written. Cheap when nothing moved (no read of the registry):
    // call it every second, beside RegistryWatcher::poll.
    bool poll();

    // {"source", "version", "applied_at" (UTC ISO 8601), "applied_from" (only when another source
    // applied it), "markers", "last_error" (words, or null), "last_error_at", "documents":
    // {"received", "applied", "unchanged", "refused", "failed", "ignored"}, "reapplied"}; version,
    // applied_at and markers are null before any document was ever applied to this store.
    [[nodiscard]] nlohmann::json status() const;

  private:
    struct Outcome; // what a call logs once the mutex is let go
    [[nodiscard]] bool managedLocked() const;
    [[nodiscard]] bool storeMovedLocked() const;
    void refuseLocked(std::size_t hash, const std::string& why, Outcome& out);
    [[nodiscard]] Expected<server::RegistryReplaceReport> applyLocked(const FleetRegistryDocument& doc,
                                                                      std::string_view bytes, Outcome& out);
    void emit(const Outcome& out) const;

    server::Store& store_;
    const std::string source_;
    Log log_;

    mutable std::mutex mutex_; // guards everything below
    std::optional<server::FleetRegistryRecord> record_;
    std::optional<FleetRegistryDocument> last_good_; // the document applied last (poll() applies it again)
    std::string last_good_bytes_;                    // ... as delivered (at most 1 MiB), compared whole
    std::uint64_t generation_seen_ = 0;              // the store's registryGeneration and dataVersion after it
    std::int64_t data_version_seen_ = -1;
    std::deque<std::size_t> refused_; // hashes of the last distinct documents refused (and logged)
    std::string last_failure_;        // the last store failure logged
    std::string last_error_;
    std::int64_t last_error_ms_ = 0;
    std::uint64_t received_ = 0, applied_ = 0, unchanged_ = 0, refused_count_ = 0, failed_ = 0, ignored_ = 0;
    std::uint64_t reapplied_ = 0;
};

} // namespace fima::fleet
