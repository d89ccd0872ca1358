// The HTTP API's router: a table of (method, path pattern, access, body limit, handler), and the
// checks every request passes before its handler runs, in this order:
//   1. the target: a path that does not decode, holds a ".." or "." segment, a backslash or a
//      NUL is 404 (nothing outside the table and the static assets is ever reached);
//   2. the route: no pattern matches -> 404, a pattern matches but not the method -> 405;
//   3. access: Viewer and Admin routes need a session (401), Admin routes an admin (403);
//   4. state-changing methods (POST, PUT, PATCH, DELETE): an Origin header, where sent, must be
//      http:// or https:// and the Host (403; the server checked the Host is this reader's); with a session the
//      X-CSRF-Token header must equal the session's (403); without one (login, first-run setup) the body must be
//      application/json, which a cross-site form cannot send without a CORS preflight that this server never grants;
//   5. the handler: a function from RequestContext to Response that a test can call alone.
//      An exception escaping it becomes 400 (a JSON type error in the body) or 500, never a
//      dead session.
// HttpServer runs 3 and 4 (admit()) as soon as a request's header is in, before its body is read.
// Paths not under /api/ that no route takes go to the static handler (GET and HEAD only).
// Thread-safety: build it on one thread, then handle() is reentrant (handlers must be thread-safe:
// the server calls them from its worker threads).
#pragma once

#include <cstddef>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "web/authenticator.hpp"
#include "web/http_message.hpp"

namespace fima::web {

enum class Access { Public, Viewer, Admin };

inline constexpr std::size_t kDefaultBodyLimit = std::size_t{64} * 1024;

// What a handler gets: the request, its decoded path and parameters, and who sent it.
struct RequestContext {
    const Request& request;
    std::string path;                                       // percent-decoded
    std::map<std::string, std::string, std::less<>> params; // from {name} in the pattern, decoded
    std::map<std::string, std::string, std::less<>> query;  // decoded
    std::optional<Principal> principal;                     // null on Public routes without a session
    std::string client;                                     // the peer's address

    [[nodiscard]] const std::string& param(std::string_view name) const;
    // The query parameter, or null.
    [[nodiscard]] const std::string* queryValue(std::string_view name) const;
    // The body as JSON, parsed within core/common/bounded_json.hpp's limits (depth 64, 16 MiB,
    // 1 Mi values, 1 MiB a string) before anything is built. Errors: an empty or malformed body
    // ("malformed JSON: ..." with where), or the limit broken ("JSON nested deeper than 64 levels").
    [[nodiscard]] Expected<nlohmann::json> json() const;
};

using Handler = std::function<Response(RequestContext&)>;

class Router {
  public:
    explicit Router(const Authenticator& auth) : auth_(auth) {}

    // `pattern`: literal segments and {name} segments ("/api/markers/{payload}"); {name} takes
    // one decoded segment. Earlier routes win.
    void add(http::verb method, const std::string& pattern, Access access, Handler handler,
             std::size_t body_limit = kDefaultBodyLimit);
    // The table, in order: each route's method, pattern ("/api/markers/{payload}") and access.
    struct RouteInfo {
        http::verb method;
        std::string pattern;
        Access access;
    };
    [[nodiscard]] std::vector<RouteInfo> routes() const;
    // For paths outside /api/ that no route takes (GET and HEAD; Public).
    void setStaticHandler(Handler handler) { static_handler_ = std::move(handler); }

    // The body limit of the route `target` names (the default for none): the server reads no more.
    [[nodiscard]] std::size_t bodyLimit(http::verb method, std::string_view target) const;
    // The checks above that need no body (3 and 4), for a request whose header alone has come:
    // null when its body may be read, else the refusal to answer instead (and close); *who the
    // session the header names (null: none), for handle(). A target or method that no route
    // takes passes: handle() answers it, its body bounded by the default.
    [[nodiscard]] std::optional<Response> admit(const Request& header, std::optional<Principal>* who) const;
    // Every check above, then the handler. `admitted`: the session admit() found for this
    // request's header (its session is not looked up again); null: look it up.
    [[nodiscard]] Response handle(const Request& request, const std::string& client,
                                  const std::optional<Principal>* admitted = nullptr) const;
    // For a WebSocket upgrade of `request`: the principal when the route at its path is a GET
    // the principal may use and its Origin, where sent, names this reader's Host (403 else),
    // else the refusal to send instead of upgrading.
    [[nodiscard]] std::variant<Principal, Response> authorizeUpgrade(const Request& request) const;

  private:
    struct Route {
        http::verb method;
        std::vector<std::string> segments;
        Access access;
        Handler handler;
        std::size_t body_limit;
    };
    struct Target {
        std::string path;
        std::vector<std::string> segments;
        std::map<std::string, std::string, std::less<>> query;
    };
    // Null when the target must be refused (404).
    [[nodiscard]] static std::optional<Target> parseTarget(std::string_view target);
    [[nodiscard]] static bool matches(const Route& route, const Target& target,
                                      std::map<std::string, std::string, std::less<>>* params);
    [[nodiscard]] std::optional<Response> refuseAccess(Access access, const std::optional<Principal>& who) const;
    // Checks 3 and 4 of `request` on `route`.
    [[nodiscard]] std::optional<Response> refuseRequest(const Route& route, const Request& request,
                                                        const std::optional<Principal>& who) const;
    // The route taking `method` at `target` (null: none; *path_known: some route takes the path).
    [[nodiscard]] const Route* findRoute(const Target& target, http::verb method, bool* path_known,
                                         std::map<std::string, std::string, std::less<>>* params) const;

    const Authenticator& auth_;
    std::vector<Route> routes_;
    Handler static_handler_;
};

} // namespace fima::web
