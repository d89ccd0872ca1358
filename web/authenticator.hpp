// The web UI's access control (docs/http-api.md, "Access"): the first start's admin account,
// logins that give a session cookie, the CSRF token that goes with each session, and the
// back-off that slows down password guessing.
//
// - Accounts live in the store (server::Store users, schema v3) with PBKDF2 hashes.
// - A login makes a random 32-byte session token, sent as the HttpOnly, SameSite=Strict cookie
//   `fima_session`; the store keeps only its SHA-256. Each session has its own random CSRF token,
//   sent as the readable cookie `fima_csrf` and in /api/auth/state, which the page echoes in the
//   `X-CSRF-Token` header of every state-changing request (double submit, checked against the
//   session's copy).
// - The first start's setup needs a one-time code (setupCode(): random, made when no account
//   exists; the service prints it in its log and a file beside the store), so that whoever reaches
//   the port first cannot make themselves admin: only someone who can read the reader's log can.
// - Failed logins (and setups with a wrong code) are counted per client address and per (user
//   name, client address); after `free_failures` in a row, each further failure blocks that
//   address, or that name from that address, for backoff_base * 2^k (at most max_backoff), and a
//   login while blocked is refused with 429 and Retry-After without checking the password. The
//   back-off slows the guessing address; it never locks the name out for the other addresses (a
//   guesser cannot lock the admin out). Nothing sleeps: the server never holds a thread for a
//   guesser.
// - An unknown user name costs one PBKDF2 run, as a known one does (no timing tells which exist).
// Thread-safety: thread-safe (the back-off table has its own mutex; the store is thread-safe).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

#include "core/common/expected.hpp"
#include "server/store/store.hpp"
#include "web/http_message.hpp"
#include "web/password_hash.hpp"

namespace fima::web {

inline constexpr std::string_view kSessionCookie = "fima_session";
inline constexpr std::string_view kCsrfCookie = "fima_csrf";
inline constexpr std::string_view kCsrfHeader = "X-CSRF-Token";

struct AuthOptions {
    int pbkdf2_iterations = kDefaultPbkdf2Iterations;
    std::chrono::seconds session_lifetime{std::chrono::hours(12)};
    int free_failures = 3;                         // failed logins in a row before the back-off starts
    std::chrono::milliseconds backoff_base{1000};  // the first block; doubles with each failure
    std::chrono::milliseconds max_backoff{60'000}; // the longest block
    std::size_t min_password_length = 8;           // bytes
    std::size_t max_password_length = 256;         // bytes (PBKDF2 takes any length; this bounds the work)
    std::size_t max_tracked_clients = 10'000;      // back-off entries kept (oldest forgotten first)
    // The clocks of the sessions' times (tests give their own): the system's wall clock, read once
    // when the authenticator is made, and the monotonic clock from then on (docs/http-api.md,
    // "Access"). Empty: the system's.
    std::function<std::int64_t()> wall_ms;
    std::function<std::chrono::steady_clock::time_point()> steady_now;
};

// Who sent a request, from its session cookie.
struct Principal {
    std::string user;
    server::UserRole role = server::UserRole::Viewer;
    std::string csrf_token;
    std::string token_hash; // the store's key of the session; never in an answer
    std::string session_id; // what names the session in answers (server::SessionRecord::id)
};

// A successful login or first-run setup: the cookies to set and who is now logged in.
struct LoginGrant {
    std::string session_token;
    Principal principal;
};

// A refused login: what to answer.
struct LoginRefusal {
    http::status status = http::status::unauthorized;
    std::string message;
    int retry_after_s = 0; // > 0 with 429
};

class Authenticator {
  public:
    using Clock = std::chrono::steady_clock;

    explicit Authenticator(server::Store& store, AuthOptions options = {});

    // True until the first account exists (the UI then shows the first-run page).
    [[nodiscard]] Expected<bool> setupRequired() const;
    // The one-time code the first-run setup needs ("ABCD-EFGH", letters and digits that cannot be
    // misread); empty once an account exists (it was made when the authenticator was, if none did).
    [[nodiscard]] std::string setupCode() const;
    // Creates the first admin and logs it in, given the setup code (subject to the back-off of
    // `client`, as a login). Refusals: accounts exist already (409), a wrong code (403), a bad
    // name or password (400), the store refusing (500).
    // `user_agent` (the request's User-Agent) is kept with the session for its list, as `client` is.
    [[nodiscard]] std::variant<LoginGrant, LoginRefusal> setup(std::string_view user, std::string_view password,
                                                               std::string_view code, std::string_view client,
                                                               Clock::time_point now, std::string_view user_agent = {});
    // Checks the password, subject to the back-off for `client` (its address) and `user`.
    [[nodiscard]] std::variant<LoginGrant, LoginRefusal> login(std::string_view user, std::string_view password,
                                                               std::string_view client, Clock::time_point now,
                                                               std::string_view user_agent = {});
    // The same check without a session granted (a user changing their own password proves the
    // current one): nothing on success; the refusals of login(), under the same back-off.
    [[nodiscard]] std::optional<LoginRefusal> verify(std::string_view user, std::string_view password,
                                                     std::string_view client, Clock::time_point now);
    // The session the request's cookie names, if it is valid and not expired. Expiry is judged on
    // sessionNowMs(), so that a step of the system clock neither ends nor stretches a session; a
    // stored session that would last longer than session_lifetime from now (written while the
    // clock was behind) is refused and deleted. The session's last use is noted in the store when
    // the one noted is kLastSeenResolution old or older: a write a minute per active session, not
    // one per request.
    [[nodiscard]] std::optional<Principal> authenticate(const Request& request) const;
    static constexpr std::int64_t kLastSeenResolution = 60'000; // ms
    // Ends the session.
    void logout(const Principal& principal);
    // Adds a user (an admin's action). Errors: as Store::addUser, a bad password.
    [[nodiscard]] Status addUser(std::string_view user, std::string_view password, server::UserRole role);
    [[nodiscard]] Status changePassword(std::string_view user, std::string_view password);

    // Set-Cookie values for a grant, and the ones that clear both cookies.
    [[nodiscard]] static std::string sessionCookie(const LoginGrant& grant, std::chrono::seconds lifetime);
    [[nodiscard]] static std::string csrfCookie(const LoginGrant& grant, std::chrono::seconds lifetime);
    [[nodiscard]] static std::string clearedCookie(std::string_view name, bool http_only);
    [[nodiscard]] const AuthOptions& options() const { return options_; }
    // The sessions' clock: the wall time when the authenticator was made plus the monotonic time
    // since (ms since 1970). Sessions are stored with it and judged by it.
    [[nodiscard]] std::int64_t sessionNowMs() const;

  private:
    struct Failures {
        int count = 0;
        Clock::time_point blocked_until{};
        Clock::time_point last{};
    };
    [[nodiscard]] Status checkPassword(std::string_view password) const;
    // login() and verify(): the user's record, or the refusal.
    [[nodiscard]] std::variant<server::UserRecord, LoginRefusal>
    checkCredentials(std::string_view user, std::string_view password, std::string_view client, Clock::time_point now);
    [[nodiscard]] Expected<LoginGrant> grant(const std::string& user, server::UserRole role, std::string_view client,
                                             std::string_view user_agent);
    // The 429 for a client or (user, client) pair that is blocked now, else null. Caller holds mutex_.
    [[nodiscard]] std::optional<LoginRefusal> blockedLocked(const std::string& client_key, const std::string& user_key,
                                                            Clock::time_point now) const;
    // Seconds until `key` may try again (0: now). Caller holds mutex_.
    [[nodiscard]] int blockedForLocked(const std::string& key, Clock::time_point now) const;
    void noteFailureLocked(const std::string& key, Clock::time_point now);

    server::Store& store_;
    const AuthOptions options_;
    const std::string dummy_hash_;   // checked for unknown users: the same cost as a wrong password
    std::int64_t start_wall_ms_ = 0; // the system clock when made: sessionNowMs()'s origin
    std::chrono::steady_clock::time_point start_steady_;
    mutable std::mutex mutex_; // guards the fields below
    std::map<std::string, Failures, std::less<>> failures_;
    std::string setup_code_; // empty: no setup (an account existed, or setup was done)
};

} // namespace fima::web
