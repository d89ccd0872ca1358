// Payloads whose DAH id pairs collide (docs/dah-pattern.md §5), found by search: with K = 2023
// about one in 4 million pairs, so "<prefix><n>" for n = 0, 1, ... meets a collision after ~2500
// payloads (the birthday bound). Shared by the registry, read-path, store and CLI tests; with a
// payload's id pair (idsOf).
#pragma once

#include <map>
#include <optional>
#include <string>
#include <utility>

#include "core/detect/dah/marker_registry.hpp"
#include "core/marker/marker_ids.hpp"

namespace fima::test {

// The (top right, bottom left) id pair of `payload` for K = `id_count` (throws if it has none).
inline detect::IdPair idsOf(const std::string& payload, int id_count = marker::kDefaultIdCount) {
    const auto ids = marker::markerIds(payload, id_count).value();
    return {ids.top_right, ids.bottom_left};
}

struct IdCollision {
    std::string first, second; // first < second in the search order, same (top right, bottom left)
};

// The first two payloads "<prefix><n>", n = first, first + 1, ... (`limit` of them), with the same
// id pair for K.
inline std::optional<IdCollision> findIdCollision(const std::string& prefix = "ST-",
                                                  int id_count = marker::kDefaultIdCount, int limit = 200000,
                                                  int first = 0) {
    std::map<std::pair<int, int>, std::string> seen;
    for (int i = first; i < first + limit; ++i) {
        std::string p = prefix + std::to_string(i);
        const auto ids = marker::markerIds(p, id_count);
        if (!ids) return std::nullopt;
        const auto [it, fresh] = seen.emplace(std::make_pair(ids->top_right, ids->bottom_left), p);
        if (!fresh) return IdCollision{it->second, std::move(p)};
    }
    return std::nullopt;
}

} // namespace fima::test
