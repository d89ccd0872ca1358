// The detector's marker registry: id pair -> the one registered payload, collisions refused.
#include <gtest/gtest.h>

#include <random>

#include "core/detect/dah/marker_registry.hpp"
#include "core/marker/marker_ids.hpp"
#include "tests/support/id_collisions.hpp"

using namespace fima;
using detect::IdPair;
using detect::MarkerRegistry;

namespace {

using test::idsOf;

} // namespace

TEST(MarkerRegistry, FindsTheOnePayloadOfAPair) {
    const auto r = MarkerRegistry::build({"ST-002", "ST-001", "ST-003", "ST-001"}, marker::kDefaultIdCount).value();
    EXPECT_EQ(r.size(), 3U); // the repeated payload is one station
    EXPECT_EQ(r.payloads(), (std::vector<std::string>{"ST-001", "ST-002", "ST-003"}));
    EXPECT_EQ(r.idCount(), marker::kDefaultIdCount);
    for (const std::string p : {"ST-001", "ST-002", "ST-003"}) {
        const auto f = r.find(idsOf(p));
        ASSERT_EQ(f.match, MarkerRegistry::Match::One) << p;
        EXPECT_EQ(*f.payload, p);
        EXPECT_EQ(r.lookup(idsOf(p)), std::vector<std::string>{p});
        EXPECT_TRUE(r.contains(p));
    }
    EXPECT_FALSE(r.contains("ST-004"));
    EXPECT_EQ(r.find(idsOf("ST-004")).match, MarkerRegistry::Match::None);
    // The pair is ordered: the swapped pair is not the station (unless it happens to be another).
    const IdPair p = idsOf("ST-001");
    EXPECT_EQ(r.find({p.bottom_left, p.top_right}).match, MarkerRegistry::Match::None);
    // Ids no pattern can carry.
    EXPECT_EQ(r.find({-1, p.bottom_left}).match, MarkerRegistry::Match::None);
    EXPECT_EQ(r.find({70000, p.bottom_left}).match, MarkerRegistry::Match::None);
    EXPECT_TRUE(r.collisions().empty());
}

TEST(MarkerRegistry, CollidingPayloadsAreAmbiguousAndListed) {
    const auto c = test::findIdCollision();
    ASSERT_TRUE(c) << "no colliding payloads found";
    ASSERT_EQ(idsOf(c->first), idsOf(c->second));
    const auto r = MarkerRegistry::build({c->second, "OTHER", c->first}, marker::kDefaultIdCount).value();
    const auto f = r.find(idsOf(c->first));
    EXPECT_EQ(f.match, MarkerRegistry::Match::Ambiguous);
    EXPECT_EQ(f.payload, nullptr);
    EXPECT_EQ(r.lookup(idsOf(c->first)).size(), 2U);
    EXPECT_EQ(r.find(idsOf("OTHER")).match, MarkerRegistry::Match::One);
    const auto collisions = r.collisions();
    ASSERT_EQ(collisions.size(), 1U);
    EXPECT_EQ(collisions[0].ids, idsOf(c->first));
    EXPECT_EQ(collisions[0].payloads,
              (std::vector<std::string>{std::min(c->first, c->second), std::max(c->first, c->second)}));
}

TEST(MarkerRegistry, TheIdCountIsPartOfTheMapping) {
    EXPECT_FALSE(MarkerRegistry::build({"A"}, 1).ok());
    EXPECT_FALSE(MarkerRegistry::build({"A"}, 2321).ok());
    const auto small = MarkerRegistry::build({"ST-001"}, 100).value();
    EXPECT_EQ(small.find(idsOf("ST-001", 100)).match, MarkerRegistry::Match::One);
    // Small K: collisions come fast; the registry lists every one of them.
    const auto c = test::findIdCollision("X", 10);
    ASSERT_TRUE(c);
    const auto r = MarkerRegistry::build({c->first, c->second}, 10).value();
    EXPECT_EQ(r.collisions().size(), 1U);
}

TEST(MarkerRegistry, ManyRandomPayloads) {
    std::mt19937 rng(3);
    std::vector<std::string> payloads;
    payloads.reserve(2000);
    for (int i = 0; i < 2000; ++i)
        payloads.push_back("P" + std::to_string(rng()));
    const auto r = MarkerRegistry::build(payloads, marker::kDefaultIdCount).value();
    std::size_t in_collisions = 0;
    for (const auto& c : r.collisions())
        in_collisions += c.payloads.size();
    std::size_t one = 0;
    for (const auto& p : r.payloads()) {
        const auto f = r.find(idsOf(p));
        if (f.match == MarkerRegistry::Match::One) {
            EXPECT_EQ(*f.payload, p);
            ++one;
        } else {
            EXPECT_EQ(f.match, MarkerRegistry::Match::Ambiguous);
        }
    }
    EXPECT_EQ(one + in_collisions, r.size());
}
