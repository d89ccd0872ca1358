#include "web/api/access.hpp"

#include "core/common/log_text.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using namespace api; // NOLINT(google-build-using-namespace): the shared request helpers

// The "user" and "password" fields of a JSON body.
Expected<std::pair<std::string, std::string>> userAndPassword(const json& body) {
    auto user = stringField(body, "user");
    if (!user) return user.error();
    auto password = stringField(body, "password");
    if (!password) return password.error();
    return std::pair{std::move(*user), std::move(*password)};
}

} // namespace

void AccessApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/auth/state", Access::Public, ctx_.handler(*this, &AccessApi::authState));
    r.add(V::post, "/api/auth/setup", Access::Public, ctx_.handler(*this, &AccessApi::authSetup));
    r.add(V::post, "/api/auth/login", Access::Public, ctx_.handler(*this, &AccessApi::authLogin));
    r.add(V::post, "/api/auth/logout", Access::Viewer, ctx_.handler(*this, &AccessApi::authLogout));
    r.add(V::get, "/api/users", Access::Admin, ctx_.handler(*this, &AccessApi::listUsers));
    r.add(V::post, "/api/users", Access::Admin, ctx_.handler(*this, &AccessApi::addUser));
    r.add(V::delete_, "/api/users/{name}", Access::Admin, ctx_.handler(*this, &AccessApi::deleteUser));
    r.add(V::put, "/api/users/{name}/password", Access::Admin, ctx_.handler(*this, &AccessApi::setPassword));
    r.add(V::put, "/api/auth/password", Access::Viewer, ctx_.handler(*this, &AccessApi::changeOwnPassword));
}

Response AccessApi::granted(const LoginGrant& grant, http::status status) const {
    Response res = jsonResponse({{"user", grant.principal.user},
                                 {"role", server::userRoleName(grant.principal.role)},
                                 {"csrf_token", grant.principal.csrf_token}},
                                status);
    const auto lifetime = ctx_.auth().options().session_lifetime;
    res.insert(http::field::set_cookie, Authenticator::sessionCookie(grant, lifetime));
    res.insert(http::field::set_cookie, Authenticator::csrfCookie(grant, lifetime));
    return res;
}

Response AccessApi::authState(RequestContext& ctx) {
    auto setup = ctx_.auth().setupRequired();
    if (!setup) return ctx_.fromError(setup.error());
    const auto who = ctx_.auth().authenticate(ctx.request);
    json j{{"setup_required", *setup}, {"logged_in", who.has_value()}};
    if (who) {
        j["user"] = who->user;
        j["role"] = server::userRoleName(who->role);
        j["csrf_token"] = who->csrf_token;
    }
    return jsonResponse(j);
}

Response AccessApi::authSetup(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto credentials = userAndPassword(*body);
    if (!credentials) return ctx_.fromError(credentials.error());
    const auto& [user, password] = *credentials;
    const auto code_field = body->find("code");
    const std::string code = code_field != body->end() && code_field->is_string() ? code_field->get<std::string>() : "";
    auto outcome = ctx_.auth().setup(user, password, code, ctx.client, Authenticator::Clock::now());
    if (auto* refusal = std::get_if<LoginRefusal>(&outcome)) {
        if (refusal->status == http::status::forbidden || refusal->status == http::status::too_many_requests)
            auditRefusal("first-run setup refused from " + ctx.client, ctx.client, refusal->status);
        return refusalResponse(*refusal);
    }
    ctx_.audit(server::EventLevel::Info, "first admin '" + logText(user, 64) + "' set up from " + ctx.client);
    if (ctx_.backend().setup_done) ctx_.backend().setup_done();
    return granted(std::get<LoginGrant>(outcome), http::status::created);
}

Response AccessApi::authLogin(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto credentials = userAndPassword(*body);
    if (!credentials) return ctx_.fromError(credentials.error());
    const auto& [user, password] = *credentials;
    auto outcome = ctx_.auth().login(user, password, ctx.client, Authenticator::Clock::now());
    if (auto* refusal = std::get_if<LoginRefusal>(&outcome)) {
        auditRefusal("login refused for '" + logText(user, 64) + "' from " + ctx.client, ctx.client, refusal->status);
        return refusalResponse(*refusal);
    }
    ctx_.audit(server::EventLevel::Info, "'" + logText(user, 64) + "' logged in from " + ctx.client);
    return granted(std::get<LoginGrant>(outcome), http::status::ok);
}

Response AccessApi::refusalResponse(const LoginRefusal& refusal) {
    Response res = errorResponse(refusal.status, refusal.message);
    if (refusal.retry_after_s > 0) res.set(http::field::retry_after, std::to_string(refusal.retry_after_s));
    return res;
}

void AccessApi::auditRefusal(const std::string& message, const std::string& client, http::status status) const {
    // A guesser's thousands a minute make one event per address a minute, with the count of the rest.
    const auto held = refusals_.admit(client, EventThrottle::Clock::now());
    if (!held) return;
    std::string line = message + " (" + std::to_string(static_cast<unsigned>(status)) + ")";
    if (*held > 0)
        line += "; " + std::to_string(*held) + " more refused from " + client + " before it, not logged each";
    ctx_.audit(server::EventLevel::Warning, line);
}

Response AccessApi::authLogout(RequestContext& ctx) {
    ctx_.auth().logout(*ctx.principal);
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' logged out");
    Response res = ok();
    res.insert(http::field::set_cookie, Authenticator::clearedCookie(kSessionCookie, true));
    res.insert(http::field::set_cookie, Authenticator::clearedCookie(kCsrfCookie, false));
    return res;
}

Response AccessApi::listUsers(RequestContext& /*ctx*/) {
    auto users = ctx_.backend().store->users();
    if (!users) return ctx_.fromError(users.error());
    json list = json::array();
    for (const auto& u : *users)
        list.push_back({{"user", u.name}, {"role", server::userRoleName(u.role)}, {"created_ms", u.created_ms}});
    return jsonResponse({{"users", list}});
}

Response AccessApi::addUser(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto credentials = userAndPassword(*body);
    if (!credentials) return ctx_.fromError(credentials.error());
    const auto& [user, password] = *credentials;
    auto role_name = stringField(*body, "role");
    if (!role_name) return ctx_.fromError(role_name.error());
    const auto role = server::parseUserRole(*role_name);
    if (!role) return errorResponse(http::status::bad_request, "role: admin or viewer");
    if (auto s = ctx_.auth().addUser(user, password, *role); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added " + *role_name + " '" + user + "'");
    return jsonResponse({{"user", user}, {"role", *role_name}}, http::status::created);
}

Response AccessApi::deleteUser(RequestContext& ctx) {
    if (auto s = ctx_.backend().store->deleteUser(ctx.param("name")); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' deleted user '" + ctx.param("name") + "'");
    return ok();
}

Response AccessApi::setPassword(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto password = stringField(*body, "password");
    if (!password) return ctx_.fromError(password.error());
    if (auto s = ctx_.auth().changePassword(ctx.param("name"), *password); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info,
               "'" + ctx.principal->user + "' changed the password of '" + ctx.param("name") + "'");
    return ok();
}

// Any logged-in user's own password, proven by the current one (under the login back-off: a
// session left open on a plant PC does not let a passer-by guess it, nor change it unproven).
Response AccessApi::changeOwnPassword(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto current = stringField(*body, "current");
    if (!current) return ctx_.fromError(current.error());
    auto password = stringField(*body, "password");
    if (!password) return ctx_.fromError(password.error());
    const std::string& user = ctx.principal->user;
    if (auto refusal = ctx_.auth().verify(user, *current, ctx.client, Authenticator::Clock::now())) {
        auditRefusal("'" + user + "' gave a wrong current password to change it, from " + ctx.client, ctx.client,
                     refusal->status);
        if (refusal->status == http::status::unauthorized) {
            return errorResponse(http::status::forbidden, "the current password is wrong: the password is not changed");
        }
        return refusalResponse(*refusal);
    }
    if (auto s = ctx_.auth().changePassword(user, *password); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info, "'" + user + "' changed their own password");
    return ok();
}

} // namespace fima::web
