#include "core/detect/datamatrix/dm_symbol.hpp"

#include <algorithm>

namespace fima::detect {

const std::string* DmDecodeCache::find(const SampledSymbol& symbol) {
    for (auto& e : entries_) {
        if (e.size == symbol.size && e.modules == symbol.modules) {
            e.used = ++clock_;
            ++hits_;
            return &e.text;
        }
    }
    ++misses_;
    return nullptr;
}

const std::string& DmDecodeCache::insert(const SampledSymbol& symbol, const std::string& text) {
    Entry* slot = nullptr;
    if (entries_.size() < kCapacity) {
        slot = &entries_.emplace_back();
    } else {
        slot = &*std::min_element(entries_.begin(), entries_.end(),
                                  [](const Entry& a, const Entry& b) { return a.used < b.used; });
    }
    slot->size = symbol.size;
    slot->modules.assign(symbol.modules.begin(), symbol.modules.end());
    slot->text.assign(text);
    slot->used = ++clock_;
    return slot->text;
}

} // namespace fima::detect
