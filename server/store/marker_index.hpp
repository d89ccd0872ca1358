// Which registered payloads a pair of ArUco ids points to. A DAH pattern's two ArUco ids derive
// from its payload (top right = CRC mod K, bottom left = CRC mod (K-1); docs/dah-pattern.md §5),
// so when a frame's Data Matrix regions are too small to decode at long range, the two ids still
// identify the station, provided exactly one registered payload maps to them. The pair is
// ordered: the detector knows which marker is top right from the pattern's orientation.
// Thread-safety: a value; const methods are reentrant.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "core/common/expected.hpp"

namespace fima::server {

struct IdPair {
    int top_right = 0;
    int bottom_left = 0;
    bool operator==(const IdPair&) const = default;
    bool operator<(const IdPair& o) const {
        return top_right != o.top_right ? top_right < o.top_right : bottom_left < o.bottom_left;
    }
};

// Payloads of the registry that share one id pair: none of them can be identified by ids alone.
struct IdPairCollision {
    IdPair ids;
    std::vector<std::string> payloads; // sorted
};

class MarkerIdIndex {
  public:
    // Indexes `payloads` for id count K. Errors: a bad K (2..2320).
    [[nodiscard]] static Expected<MarkerIdIndex> build(const std::vector<std::string>& payloads, int id_count);

    // Every indexed payload mapping to `ids` (sorted): one is an identification, more is
    // ambiguous and must be refused by the caller, none is an unknown station.
    [[nodiscard]] std::vector<std::string> lookup(IdPair ids) const;
    // Every pair that two or more payloads share.
    [[nodiscard]] std::vector<IdPairCollision> collisions() const;
    [[nodiscard]] int idCount() const { return id_count_; }
    [[nodiscard]] std::size_t size() const { return size_; }

  private:
    std::map<IdPair, std::vector<std::string>> by_ids_;
    int id_count_ = 0;
    std::size_t size_ = 0;
};

} // namespace fima::server
