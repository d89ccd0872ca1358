// libFuzzer target: arbitrary bytes as the fleet's registry document (a retained MQTT message,
// server/fleet/fleet_registry.hpp) through parseFleetRegistry, and every accepted one applied to a
// store (Store::replaceRegistry), as FleetRegistrySync applies it. Beyond the sanitizers' checks
// it aborts when
// - an accepted document breaks a rule it was checked for: a version of 1 to 64 bytes, at most
//   10 000 stations, each valid as the store's registry takes it (validateMarkerEntry), no payload
//   twice; or its JSON (fleetRegistryJson) does not parse again to the same document;
// - a refusal is empty or longer than 512 bytes (errors are one line in words);
// - an accepted document applied to the store does not leave the registry its stations (by
//   payload, with their names and notes) and the record its version, or the same document applied
//   again writes anything.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <set>
#include <string>
#include <string_view>

#include <unistd.h>

#include "server/fleet/fleet_registry.hpp"
#include "server/store/store.hpp"

namespace fs = fima::server;
namespace fleet = fima::fleet;

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

fs::Store& store() {
    static const std::string path =
        (std::filesystem::temp_directory_path() / ("fima-fuzz-fleet-" + std::to_string(::getpid()) + ".db")).string();
    static std::unique_ptr<fs::Store> s = [] {
        for (const char* suffix : {"", "-wal", "-shm"})
            std::filesystem::remove(path + suffix);
        auto opened = fs::Store::open(path);
        check(opened.ok());
        return std::move(*opened);
    }();
    return *s;
}

bool sameDocument(const fleet::FleetRegistryDocument& a, const fleet::FleetRegistryDocument& b) {
    if (a.version != b.version || a.markers.size() != b.markers.size()) return false;
    for (std::size_t i = 0; i < a.markers.size(); ++i) {
        const auto& x = a.markers[i];
        const auto& y = b.markers[i];
        if (x.payload != y.payload || x.name != y.name || x.note != y.note) return false;
    }
    return true;
}

void checkApplied(const fleet::FleetRegistryDocument& doc) {
    fs::Store& s = store();
    auto first = s.replaceRegistry(doc.markers, {"fuzz", doc.version, 0, 0});
    check(first.ok());
    auto list = s.markers();
    check(list.ok() && list->size() == doc.markers.size());
    for (const auto& m : doc.markers) {
        const auto it = std::find_if(list->begin(), list->end(), [&](const auto& e) { return e.payload == m.payload; });
        check(it != list->end() && it->name == m.name && it->note == m.note);
    }
    auto record = s.fleetRegistryRecord();
    check(record.ok() && record->has_value() && (*record)->version == doc.version &&
          (*record)->markers == static_cast<std::int64_t>(doc.markers.size()));
    const auto generation = s.registryGeneration();
    auto again = s.replaceRegistry(doc.markers, {"fuzz", doc.version, 0, 0});
    check(again.ok() && !again->written && s.registryGeneration() == generation);
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    auto doc = fleet::parseFleetRegistry(text);
    if (!doc) {
        check(!doc.error().message.empty() && doc.error().message.size() <= 512);
        return 0;
    }
    check(size <= fleet::kFleetRegistryMaxBytes);
    check(!doc->version.empty() && doc->version.size() <= fleet::kFleetRegistryMaxVersionBytes);
    check(doc->markers.size() <= fleet::kFleetRegistryMaxMarkers);
    std::set<std::string_view> seen;
    for (const auto& m : doc->markers) {
        check(fs::validateMarkerEntry(m).ok());
        check(seen.insert(m.payload).second);
    }
    auto again = fleet::parseFleetRegistry(fleet::fleetRegistryJson(*doc).dump());
    check(again.ok() && sameDocument(*doc, *again));
    checkApplied(*doc);
    return 0;
}
