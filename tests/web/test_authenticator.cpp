// Web sessions and the clock (docs/http-api.md, "Access"): the authenticator's clocks are given,
// so that the system clock can be stepped without touching the machine's.
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <variant>

#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "web/authenticator.hpp"

using fima::server::Store;
using fima::server::testing::TempDir;
using fima::web::Authenticator;
using namespace std::chrono_literals;

namespace {

constexpr std::int64_t kDayMs = 86'400'000;

fima::web::Request withSession(const std::string& token) {
    fima::web::Request r;
    r.set(boost::beast::http::field::cookie, std::string(fima::web::kSessionCookie) + "=" + token);
    return r;
}

} // namespace

TEST(WebSessions, AStepOfTheSystemClockNeitherEndsNorStretchesASession) {
    TempDir dir;
    auto store = Store::open(dir.file("fima.db"));
    ASSERT_TRUE(store) << store.error().message;
    std::int64_t wall = 20'000 * kDayMs;
    std::chrono::steady_clock::time_point steady{};
    fima::web::AuthOptions o;
    o.pbkdf2_iterations = 1000;
    o.session_lifetime = 12h;
    o.wall_ms = [&] { return wall; };
    o.steady_now = [&] { return steady; };
    Authenticator auth(**store, o);
    ASSERT_TRUE(auth.addUser("admin", "password-1", fima::server::UserRole::Admin));
    auto login = auth.login("admin", "password-1", "127.0.0.1", steady);
    ASSERT_TRUE(std::holds_alternative<fima::web::LoginGrant>(login));
    const auto request = withSession(std::get<fima::web::LoginGrant>(login).session_token);
    ASSERT_TRUE(auth.authenticate(request).has_value());

    wall += 30 * kDayMs; // a forward step past the lifetime: the session goes on
    steady += 1h;
    EXPECT_TRUE(auth.authenticate(request).has_value());
    wall -= 60 * kDayMs; // a backward step: it still ends 12 h after the login
    steady += 10h;
    EXPECT_TRUE(auth.authenticate(request).has_value());
    steady += 1h + 1s;
    EXPECT_FALSE(auth.authenticate(request).has_value());
}

TEST(WebSessions, AStoredSessionThatWouldOutliveItsLifetimeIsRefusedAndDeleted) {
    TempDir dir;
    auto store = Store::open(dir.file("fima.db"));
    ASSERT_TRUE(store);
    fima::web::AuthOptions o;
    o.pbkdf2_iterations = 1000;
    o.session_lifetime = 12h;
    o.wall_ms = [] { return 20'000 * kDayMs; };
    o.steady_now = [] { return std::chrono::steady_clock::time_point{}; };
    Authenticator auth(**store, o);
    ASSERT_TRUE(auth.addUser("admin", "password-1", fima::server::UserRole::Admin));
    // Written by a run whose clock was 10 days ahead: it would last 10 days more.
    const std::string token = "token-of-an-earlier-run";
    const std::int64_t then = 20'010 * kDayMs;
    ASSERT_TRUE((*store)->addSession({fima::web::sha256Hex(token), "admin", "csrf", then, then + 12 * 3'600'000}));
    EXPECT_FALSE(auth.authenticate(withSession(token)).has_value());
    EXPECT_FALSE((*store)->session(fima::web::sha256Hex(token), 0)->has_value()) << "deleted";
}
