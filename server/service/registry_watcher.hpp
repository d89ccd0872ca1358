// The store's marker registry as the detector's ids+registry read (setting
// detector.identify_by_aruco_pair, docs/store.md §4): loaded at start and again within a poll of
// any change, the reader's own (Store::registryGeneration) or another process's (`fima config
// markers add`: Store::dataVersion moved and the payloads differ), handed to the pipeline
// through `publish`, its Data Matrix symbols computed off the caller's thread before a frame
// needs them. A failed read keeps
// the registry the detector had: nothing is lost by a store that cannot be read for a moment.
// Threads: load() and poll() on the caller's (the service's io thread); one short-lived warm-up
// thread per loaded registry (~0.2 ms a payload), joined before the next and by the destructor.
// Thread-safety: thread-bound to the caller.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "core/detect/dah/marker_registry.hpp"
#include "server/store/store.hpp"

namespace fima::server {

class RegistryWatcher {
  public:
    using Publish = std::function<void(std::shared_ptr<const detect::MarkerRegistry>)>;
    // An event for the log: level, source ("registry") and message.
    using Log = std::function<void(EventLevel, const std::string& source, const std::string& message)>;

    // `identify_by_ids` false: the read is off, publish(nullptr) at each load. `id_count`: the DAH
    // mapping's K (detector.id_count).
    RegistryWatcher(const Store& store, bool identify_by_ids, int id_count, Publish publish, Log log);
    ~RegistryWatcher();
    RegistryWatcher(const RegistryWatcher&) = delete;
    RegistryWatcher& operator=(const RegistryWatcher&) = delete;

    // Reads the registry now and publishes it (logged: its size, and the payloads that share an id
    // pair and so are read by Data Matrix only).
    void load();
    // load() when the store's registry changed since the last load; true when it did.
    bool poll();
    // The registry last published (null before a load, or when the read is off).
    [[nodiscard]] std::shared_ptr<const detect::MarkerRegistry> current() const { return current_; }
    // Waits for the warm-up of the registry last published (tests; the destructor does it too).
    void waitForWarmUp();

  private:
    const Store& store_;
    const bool identify_by_ids_;
    const int id_count_;
    Publish publish_;
    Log log_;
    // Another process wrote to the store since the last look, and the payloads it holds now
    // differ from those published (a setting or an event written elsewhere changes nothing).
    bool changedElsewhere();

    std::uint64_t generation_ = 0;
    std::int64_t data_version_ = -1; // Store::dataVersion() at the last look (-1: unknown)
    bool loaded_ = false;
    std::shared_ptr<const detect::MarkerRegistry> current_;
    std::thread warmup_;
};

} // namespace fima::server
