#include "server/store/marker_index.hpp"

#include <algorithm>

#include "core/marker/marker_ids.hpp"

namespace fima::server {

Expected<MarkerIdIndex> MarkerIdIndex::build(const std::vector<std::string>& payloads, int id_count) {
    if (auto s = marker::validateIdCount(id_count); !s) return s.error();
    MarkerIdIndex index;
    index.id_count_ = id_count;
    for (const auto& payload : payloads) {
        auto ids = marker::markerIds(payload, id_count);
        if (!ids) return ids.error();
        index.by_ids_[IdPair{ids->top_right, ids->bottom_left}].push_back(payload);
        ++index.size_;
    }
    for (auto& [ids, list] : index.by_ids_)
        std::sort(list.begin(), list.end());
    return index;
}

std::vector<std::string> MarkerIdIndex::lookup(IdPair ids) const {
    const auto it = by_ids_.find(ids);
    return it == by_ids_.end() ? std::vector<std::string>{} : it->second;
}

std::vector<IdPairCollision> MarkerIdIndex::collisions() const {
    std::vector<IdPairCollision> out;
    for (const auto& [ids, list] : by_ids_) {
        if (list.size() > 1) out.push_back({ids, list});
    }
    return out;
}

} // namespace fima::server
