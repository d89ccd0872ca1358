#include "core/detect/dah/marker_registry.hpp"

#include <algorithm>

#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"

namespace fima::detect {
namespace {

// Ids are below 2320, so both fit 16 bits.
std::uint32_t keyOf(IdPair ids) {
    return (static_cast<std::uint32_t>(ids.top_right) << 16U) | static_cast<std::uint32_t>(ids.bottom_left);
}
IdPair pairOf(std::uint32_t key) { return {static_cast<int>(key >> 16U), static_cast<int>(key & 0xFFFFU)}; }

MarkerRegistry::SymbolCodewords symbolCodewords(const std::string& payload) {
    MarkerRegistry::SymbolCodewords out;
    const auto symbols = marker::dahDataMatrixSymbols(payload);
    if (!symbols) return out;
    for (std::size_t k = 0; k < 2; ++k) {
        if (!readDmCodewords((*symbols)[k].modules, out.codewords[k])) return {};
    }
    out.size = (*symbols)[0].modules.size();
    out.data_codewords = (*symbols)[0].data_codewords;
    return out;
}

} // namespace

Expected<MarkerRegistry> MarkerRegistry::build(std::vector<std::string> payloads, int id_count) {
    if (auto s = marker::validateIdCount(id_count); !s) return s.error();
    MarkerRegistry r;
    r.id_count_ = id_count;
    std::sort(payloads.begin(), payloads.end());
    payloads.erase(std::unique(payloads.begin(), payloads.end()), payloads.end());
    r.payloads_ = std::move(payloads);
    r.by_ids_.reserve(r.payloads_.size());
    for (std::size_t i = 0; i < r.payloads_.size(); ++i) {
        const auto ids = marker::markerIds(r.payloads_[i], id_count); // K is valid: cannot fail
        r.by_ids_.push_back({keyOf({ids->top_right, ids->bottom_left}), static_cast<std::uint32_t>(i)});
    }
    // Payloads are sorted, so equal keys keep their payloads in order.
    std::stable_sort(r.by_ids_.begin(), r.by_ids_.end(), [](const Entry& a, const Entry& b) { return a.key < b.key; });
    return r;
}

void MarkerRegistry::prepareSymbols() const {
    std::call_once(symbols_->once, [this] {
        symbols_->by_payload.reserve(payloads_.size());
        for (const auto& p : payloads_)
            symbols_->by_payload.push_back(symbolCodewords(p));
    });
}

const MarkerRegistry::SymbolCodewords& MarkerRegistry::symbolsOf(std::size_t index) const {
    prepareSymbols();
    return symbols_->by_payload[index];
}

std::pair<const MarkerRegistry::Entry*, const MarkerRegistry::Entry*> MarkerRegistry::entriesOf(IdPair ids) const {
    const Entry* begin = by_ids_.data();
    const Entry* end = begin + by_ids_.size();
    if (ids.top_right < 0 || ids.bottom_left < 0 || ids.top_right > 0xFFFF || ids.bottom_left > 0xFFFF) {
        return {end, end};
    }
    const std::uint32_t key = keyOf(ids);
    const Entry* first = std::lower_bound(begin, end, key, [](const Entry& e, std::uint32_t k) { return e.key < k; });
    const Entry* last = first;
    while (last != end && last->key == key)
        ++last;
    return {first, last};
}

MarkerRegistry::Found MarkerRegistry::find(IdPair ids) const {
    const auto [first, last] = entriesOf(ids);
    if (first == last) return {};
    if (last - first > 1) return {Match::Ambiguous, nullptr};
    return {Match::One, &payloads_[first->index]};
}

std::vector<std::string> MarkerRegistry::lookup(IdPair ids) const {
    std::vector<std::string> out;
    const auto [first, last] = entriesOf(ids);
    for (const Entry* e = first; e != last; ++e)
        out.push_back(payloads_[e->index]);
    return out;
}

std::vector<IdPairCollision> MarkerRegistry::collisions() const {
    std::vector<IdPairCollision> out;
    for (std::size_t i = 0; i < by_ids_.size();) {
        std::size_t j = i + 1;
        while (j < by_ids_.size() && by_ids_[j].key == by_ids_[i].key)
            ++j;
        if (j - i > 1) {
            IdPairCollision c{pairOf(by_ids_[i].key), {}};
            for (std::size_t k = i; k < j; ++k)
                c.payloads.push_back(payloads_[by_ids_[k].index]);
            out.push_back(std::move(c));
        }
        i = j;
    }
    return out;
}

bool MarkerRegistry::contains(std::string_view payload) const {
    return std::binary_search(payloads_.begin(), payloads_.end(), payload,
                              [](std::string_view a, std::string_view b) { return a < b; });
}

} // namespace fima::detect
