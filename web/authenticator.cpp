#include "web/authenticator.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <utility>

namespace fima::web {
namespace {

std::int64_t wallMs() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

std::string cookie(std::string_view name, std::string_view value, std::chrono::seconds max_age, bool http_only) {
    std::string c = std::string(name) + "=" + std::string(value) +
                    "; Path=/; SameSite=Strict; Max-Age=" + std::to_string(max_age.count());
    if (http_only) c += "; HttpOnly";
    return c;
}

// Eight characters of an alphabet without 0/O, 1/I/L (40 bits), "ABCD-EFGH".
std::string makeSetupCode() {
    static constexpr std::string_view kAlphabet = "ABCDEFGHJKMNPQRSTUVWXYZ23456789";
    std::random_device random; // the kernel's CSPRNG (getrandom) in libstdc++
    std::uniform_int_distribution<std::size_t> pick(0, kAlphabet.size() - 1);
    std::string code;
    for (std::size_t i = 0; i < 8; ++i) {
        if (i == 4) code += '-';
        code += kAlphabet[pick(random)];
    }
    return code;
}

} // namespace

Authenticator::Authenticator(server::Store& store, AuthOptions options)
    : store_(store), options_(std::move(options)), dummy_hash_(hashPassword(randomToken(), options_.pbkdf2_iterations)),
      start_wall_ms_(options_.wall_ms ? options_.wall_ms() : wallMs()),
      start_steady_(options_.steady_now ? options_.steady_now() : std::chrono::steady_clock::now()) {
    if (auto required = setupRequired(); required && *required) setup_code_ = makeSetupCode();
}

std::int64_t Authenticator::sessionNowMs() const {
    const auto steady = options_.steady_now ? options_.steady_now() : std::chrono::steady_clock::now();
    return start_wall_ms_ + std::chrono::duration_cast<std::chrono::milliseconds>(steady - start_steady_).count();
}

std::string Authenticator::setupCode() const {
    const std::lock_guard lock(mutex_);
    return setup_code_;
}

Expected<bool> Authenticator::setupRequired() const {
    auto n = store_.userCount();
    if (!n) return n.error();
    return *n == 0;
}

Status Authenticator::checkPassword(std::string_view password) const {
    if (password.size() < options_.min_password_length)
        return invalidArgument("password: at least " + std::to_string(options_.min_password_length) + " characters");
    if (password.size() > options_.max_password_length)
        return invalidArgument("password: at most " + std::to_string(options_.max_password_length) + " characters");
    return Done{};
}

Expected<LoginGrant> Authenticator::grant(const std::string& user, server::UserRole role, std::string_view client,
                                          std::string_view user_agent) {
    LoginGrant g;
    g.session_token = randomToken();
    g.principal.user = user;
    g.principal.role = role;
    g.principal.csrf_token = randomToken();
    g.principal.token_hash = sha256Hex(g.session_token);
    const std::int64_t now = sessionNowMs();
    const auto lifetime_ms = std::chrono::duration_cast<std::chrono::milliseconds>(options_.session_lifetime).count();
    server::SessionRecord session{g.principal.token_hash, user, g.principal.csrf_token, now, now + lifetime_ms};
    session.client = std::string(client);
    session.user_agent = std::string(user_agent);
    if (auto s = store_.addSession(session); !s) return s.error();
    // Expired sessions go now and then; a failure here changes nothing for this login.
    static_cast<void>(store_.pruneSessions(now));
    return g;
}

std::variant<LoginGrant, LoginRefusal> Authenticator::setup(std::string_view user, std::string_view password,
                                                            std::string_view code, std::string_view client,
                                                            Clock::time_point now, std::string_view user_agent) {
    const std::string client_key = "client:" + std::string(client);
    {
        const std::lock_guard lock(mutex_);
        if (auto refusal = blockedLocked(client_key, client_key, now)) return *refusal;
        if (setup_code_.empty())
            return LoginRefusal{http::status::conflict, "the first admin is already set up: log in", 0};
        if (!constantTimeEquals(code, setup_code_)) {
            noteFailureLocked(client_key, now);
            return LoginRefusal{http::status::forbidden,
                                "wrong or missing setup code (the one-time code in the reader's log at its start)", 0};
        }
    }
    if (auto s = checkPassword(password); !s) return LoginRefusal{http::status::bad_request, s.error().message, 0};
    server::UserRecord record{std::string(user), hashPassword(password, options_.pbkdf2_iterations),
                              server::UserRole::Admin};
    if (auto s = store_.addUser(record, true); !s) {
        const bool exists = s.error().message.find("already set up") != std::string::npos;
        const auto status = exists                                           ? http::status::conflict
                            : s.error().code == Error::Code::InvalidArgument ? http::status::bad_request
                                                                             : http::status::internal_server_error;
        return LoginRefusal{status,
                            status == http::status::internal_server_error ? "the store failed; see the event log"
                                                                          : s.error().message,
                            0};
    }
    {
        const std::lock_guard lock(mutex_);
        setup_code_.clear();
        failures_.erase(client_key);
    }
    auto g = grant(record.name, record.role, client, user_agent);
    if (!g) return LoginRefusal{http::status::internal_server_error, "the store failed; see the event log", 0};
    return std::move(*g);
}

std::optional<LoginRefusal> Authenticator::blockedLocked(const std::string& client_key, const std::string& user_key,
                                                         Clock::time_point now) const {
    const int wait = std::max(blockedForLocked(client_key, now), blockedForLocked(user_key, now));
    if (wait <= 0) return std::nullopt;
    return LoginRefusal{http::status::too_many_requests,
                        "too many failed logins: try again in " + std::to_string(wait) + " s", wait};
}

int Authenticator::blockedForLocked(const std::string& key, Clock::time_point now) const {
    const auto it = failures_.find(key);
    if (it == failures_.end() || it->second.blocked_until <= now) return 0;
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(it->second.blocked_until - now).count();
    return static_cast<int>((ms + 999) / 1000);
}

void Authenticator::noteFailureLocked(const std::string& key, Clock::time_point now) {
    if (failures_.size() >= options_.max_tracked_clients && failures_.find(key) == failures_.end()) {
        // Forget the entry idle the longest: the table stays bounded whatever a scanner sends.
        const auto oldest = std::min_element(failures_.begin(), failures_.end(), [](const auto& a, const auto& b) {
            return a.second.last < b.second.last;
        });
        failures_.erase(oldest);
    }
    Failures& f = failures_[key];
    f.count += 1;
    f.last = now;
    const int over = f.count - options_.free_failures;
    if (over > 0) {
        const double factor = std::pow(2.0, std::min(over - 1, 20));
        const auto block =
            std::min(options_.max_backoff, std::chrono::milliseconds(static_cast<std::int64_t>(
                                               static_cast<double>(options_.backoff_base.count()) * factor)));
        f.blocked_until = now + block;
    }
}

std::variant<server::UserRecord, LoginRefusal> Authenticator::checkCredentials(std::string_view user,
                                                                               std::string_view password,
                                                                               std::string_view client,
                                                                               Clock::time_point now) {
    // The back-off keys: this address (whatever names it tries) and this name from this address.
    // A name alone is no key: then any address could lock its owner out.
    const std::string client_key = "client:" + std::string(client);
    const std::string user_key = "user:" + std::string(client) + "/" + std::string(user);
    {
        const std::lock_guard lock(mutex_);
        if (auto refusal = blockedLocked(client_key, user_key, now)) return *refusal;
    }
    auto record = store_.user(user);
    if (!record) return LoginRefusal{http::status::internal_server_error, "the store failed; see the event log", 0};
    // An unknown user costs the same hashing as a wrong password (no timing hint of which names
    // exist): one PBKDF2 run over the dummy hash, made with the same iterations.
    const bool ok = *record ? verifyPassword(password, (*record)->password_hash)
                            : (static_cast<void>(verifyPassword(password, dummy_hash_)), false);
    if (!ok) {
        const std::lock_guard lock(mutex_);
        noteFailureLocked(client_key, now);
        noteFailureLocked(user_key, now);
        return LoginRefusal{http::status::unauthorized, "wrong user name or password", 0};
    }
    {
        const std::lock_guard lock(mutex_);
        failures_.erase(client_key);
        failures_.erase(user_key);
    }
    return std::move(**record);
}

std::variant<LoginGrant, LoginRefusal> Authenticator::login(std::string_view user, std::string_view password,
                                                            std::string_view client, Clock::time_point now,
                                                            std::string_view user_agent) {
    auto checked = checkCredentials(user, password, client, now);
    if (auto* refusal = std::get_if<LoginRefusal>(&checked)) return *refusal;
    const auto& record = std::get<server::UserRecord>(checked);
    auto g = grant(record.name, record.role, client, user_agent);
    if (!g) return LoginRefusal{http::status::internal_server_error, "the store failed; see the event log", 0};
    return std::move(*g);
}

std::optional<LoginRefusal> Authenticator::verify(std::string_view user, std::string_view password,
                                                  std::string_view client, Clock::time_point now) {
    auto checked = checkCredentials(user, password, client, now);
    if (auto* refusal = std::get_if<LoginRefusal>(&checked)) return *refusal;
    return std::nullopt;
}

std::optional<Principal> Authenticator::authenticate(const Request& request) const {
    const std::string token = cookieValue(request, kSessionCookie);
    if (token.empty() || token.size() > 128) return std::nullopt;
    const std::string hash = sha256Hex(token);
    const std::int64_t now = sessionNowMs();
    auto found = store_.session(hash, now);
    if (!found || !*found) return std::nullopt;
    const auto lifetime_ms = std::chrono::duration_cast<std::chrono::milliseconds>(options_.session_lifetime).count();
    if ((*found)->first.expires_ms - now > lifetime_ms) {
        // Stored by a run whose clock was behind this one's: it would outlast its lifetime.
        static_cast<void>(store_.deleteSession(hash));
        return std::nullopt;
    }
    const server::SessionRecord& session = (*found)->first;
    if (now - session.last_seen_ms >= kLastSeenResolution) {
        // A store that cannot write keeps the older time: the session is still good.
        static_cast<void>(store_.touchSession(hash, now));
    }
    return Principal{session.user_name, (*found)->second, session.csrf_token, hash, session.id};
}

void Authenticator::logout(const Principal& principal) {
    static_cast<void>(store_.deleteSession(principal.token_hash));
}

Status Authenticator::addUser(std::string_view user, std::string_view password, server::UserRole role) {
    if (auto s = checkPassword(password); !s) return s;
    return store_.addUser({std::string(user), hashPassword(password, options_.pbkdf2_iterations), role});
}

Status Authenticator::changePassword(std::string_view user, std::string_view password) {
    if (auto s = checkPassword(password); !s) return s;
    return store_.setUserPassword(user, hashPassword(password, options_.pbkdf2_iterations));
}

std::string Authenticator::sessionCookie(const LoginGrant& grant, std::chrono::seconds lifetime) {
    return cookie(kSessionCookie, grant.session_token, lifetime, true);
}

std::string Authenticator::csrfCookie(const LoginGrant& grant, std::chrono::seconds lifetime) {
    return cookie(kCsrfCookie, grant.principal.csrf_token, lifetime, false);
}

std::string Authenticator::clearedCookie(std::string_view name, bool http_only) {
    return cookie(name, "", std::chrono::seconds(0), http_only);
}

} // namespace fima::web
