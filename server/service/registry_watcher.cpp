#include "server/service/registry_watcher.hpp"

#include <algorithm>
#include <utility>
#include <vector>

namespace fima::server {

RegistryWatcher::RegistryWatcher(const Store& store, bool identify_by_ids, int id_count, Publish publish, Log log)
    : store_(store), identify_by_ids_(identify_by_ids), id_count_(id_count), publish_(std::move(publish)),
      log_(std::move(log)) {}

RegistryWatcher::~RegistryWatcher() { waitForWarmUp(); }

void RegistryWatcher::waitForWarmUp() {
    if (warmup_.joinable()) warmup_.join();
}

void RegistryWatcher::load() {
    generation_ = store_.registryGeneration();
    if (auto v = store_.dataVersion()) data_version_ = *v;
    loaded_ = true;
    if (!identify_by_ids_) {
        current_.reset();
        publish_(nullptr);
        return;
    }
    auto index = store_.markerIdIndex(id_count_);
    if (!index) {
        // The read goes on with the registry it had: a failed read of the store loses nothing.
        log_(EventLevel::Warning, "registry", "cannot read the marker registry: " + index.error().message);
        data_version_ = -1; // another process's change is looked at again at the next poll
        return;
    }
    const auto collisions = index->collisions();
    const std::size_t size = index->size();
    auto registry = std::make_shared<const detect::MarkerRegistry>(std::move(*index));
    waitForWarmUp();
    warmup_ = std::thread([registry] { registry->prepareSymbols(); });
    current_ = registry;
    publish_(std::move(registry));
    std::string message = "ids+registry read with " + std::to_string(size) + " registered payloads";
    if (!collisions.empty()) {
        std::size_t refused = 0;
        for (const auto& c : collisions)
            refused += c.payloads.size();
        message += "; " + std::to_string(refused) +
                   " of them share an id pair and are read by Data Matrix only "
                   "(`fima config markers collisions`)";
    }
    log_(collisions.empty() ? EventLevel::Info : EventLevel::Warning, "registry", message);
}

bool RegistryWatcher::changedElsewhere() {
    const auto version = store_.dataVersion();
    if (!version || *version == data_version_) return false;
    data_version_ = *version;
    if (!identify_by_ids_) return false; // nothing is published but null
    auto list = store_.markers();
    if (!list) return false; // the registry the detector has stays; the next write is looked at again
    std::vector<std::string> now;
    now.reserve(list->size());
    for (auto& e : *list)
        now.push_back(std::move(e.payload));
    std::sort(now.begin(), now.end());
    std::vector<std::string> published;
    if (current_) published.assign(current_->payloads().begin(), current_->payloads().end());
    std::sort(published.begin(), published.end());
    return now != published;
}

bool RegistryWatcher::poll() {
    if (loaded_ && store_.registryGeneration() == generation_ && !changedElsewhere()) return false;
    load();
    return true;
}

} // namespace fima::server
