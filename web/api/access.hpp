// Accounts and sessions: first-run setup, login, logout, users, roles, passwords, the sessions
// listed and ended (docs/http-api.md "Access",
// docs/security.md). Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

#include "web/api/api_context.hpp"
#include "web/event_throttle.hpp"

namespace fima::web {

class AccessApi {
  public:
    explicit AccessApi(ApiContext& ctx) : ctx_(ctx) {}
    void addRoutes(Router& router);

  private:
    Response authState(RequestContext& ctx);
    Response authSetup(RequestContext& ctx);
    Response authLogin(RequestContext& ctx);
    Response authLogout(RequestContext& ctx);
    Response listUsers(RequestContext& ctx);
    Response addUser(RequestContext& ctx);
    Response deleteUser(RequestContext& ctx);
    Response setPassword(RequestContext& ctx);
    Response changeOwnPassword(RequestContext& ctx);
    Response setRole(RequestContext& ctx);
    Response listSessions(RequestContext& ctx);
    Response listOwnSessions(RequestContext& ctx);
    Response endSession(RequestContext& ctx);
    Response endOtherSessions(RequestContext& ctx);

    // Grants a login: the cookies and the body.
    [[nodiscard]] Response granted(const LoginGrant& grant, http::status status) const;
    // A refused login or setup: audited, but at most once a minute per client address (the
    // count of the others in the next line).
    void auditRefusal(const std::string& message, const std::string& client, http::status status) const;
    [[nodiscard]] static Response refusalResponse(const LoginRefusal& refusal);

    ApiContext& ctx_;
    mutable EventThrottle refusals_; // of refused logins, by client address
};

} // namespace fima::web
