// The plant's marker registry as the detector uses it: which registered payload a pair of ArUco
// ids points to. A DAH pattern's two ArUco ids derive from its payload (top right = CRC-32 mod K,
// bottom left = CRC-32 mod (K-1); docs/dah-pattern.md §5), so where no Data Matrix of a pattern
// decodes (long range, occlusion), its two ids still name the station, provided exactly one
// registered payload maps to them: the ids+registry read (docs/detector.md). The pair is ordered:
// the detector knows which marker is top right from the pattern's geometry.
//
// With K = 2023 there are 2023 x 2022 = 4,090,506 pairs; among n payloads n^2 / 8.2 million pairs
// are shared on average, so some two share one with a probability of 1 - exp(-n^2 / 8.2 million)
// (1% at 290 payloads, 39% at 2000). Payloads that share a pair are
// never identified by ids alone (find() says Ambiguous); collisions() lists them so that a plant
// can see which stations need their Data Matrix to be read.
// Thread-safety: immutable after build(); const methods are reentrant. Share one through a
// std::shared_ptr<const MarkerRegistry> (DetectorOptions::registry).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/common/expected.hpp"

namespace fima::detect {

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

class MarkerRegistry {
  public:
    // Indexes `payloads` for id count K. A payload given twice is registered once (it is the same
    // station). Errors: a bad K (2..2320).
    [[nodiscard]] static Expected<MarkerRegistry> build(std::vector<std::string> payloads, int id_count);

    enum class Match { None, One, Ambiguous };
    struct Found {
        Match match = Match::None;
        const std::string* payload = nullptr; // the one payload (Match::One only); owned by the registry
    };
    // The payload `ids` names. Allocates nothing.
    [[nodiscard]] Found find(IdPair ids) const;

    // Every registered payload mapping to `ids` (sorted): one is an identification, more are
    // ambiguous and must be refused, none is an unknown station.
    [[nodiscard]] std::vector<std::string> lookup(IdPair ids) const;
    // Every pair that two or more payloads share, by pair.
    [[nodiscard]] std::vector<IdPairCollision> collisions() const;
    [[nodiscard]] bool contains(std::string_view payload) const;

    // The codewords of the two Data Matrix symbols a DAH of payloads()[index] carries, as the
    // generator prints them (marker::dahDataMatrixSymbols): what the registry symbol match
    // compares sampled symbols with (dm_registry.hpp). Computed for every payload on the first
    // call (of any thread; the others wait): ~0.2 ms a payload, 0.45 s for 2000. Copies of a
    // registry share them.
    struct SymbolCodewords {
        int size = 0; // n of both n x n symbols (0: the payload fits no square symbol)
        int data_codewords = 0;
        std::array<std::vector<std::uint8_t>, 2> codewords; // top-left ("%"), bottom-right ("&"): data, then ECC
    };
    [[nodiscard]] const SymbolCodewords& symbolsOf(std::size_t index) const;
    // Computes them now (a server does so on a thread of its own, before a frame needs them).
    void prepareSymbols() const;

    [[nodiscard]] int idCount() const { return id_count_; }
    [[nodiscard]] std::size_t size() const { return payloads_.size(); }
    [[nodiscard]] const std::vector<std::string>& payloads() const { return payloads_; } // sorted

  private:
    struct Entry {
        std::uint32_t key = 0;   // top_right << 16 | bottom_left
        std::uint32_t index = 0; // into payloads_
    };
    // The entries of `ids` (an empty range for ids no pattern can have).
    [[nodiscard]] std::pair<const Entry*, const Entry*> entriesOf(IdPair ids) const;

    std::vector<std::string> payloads_; // sorted, unique
    struct Symbols {
        std::once_flag once;
        std::vector<SymbolCodewords> by_payload;
    };
    std::shared_ptr<Symbols> symbols_ = std::make_shared<Symbols>();
    std::vector<Entry> by_ids_; // sorted by key, then payload
    int id_count_ = 0;
};

} // namespace fima::detect
