#include "web/api/access.hpp"

#include <algorithm>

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

std::string userAgent(const RequestContext& ctx) { return std::string(ctx.request[http::field::user_agent]); }

// A session as its list shows it: never its token's hash or its CSRF token.
json sessionJson(const server::SessionRecord& s, const Principal& asking) {
    return {{"id", s.id},
            {"user", s.user_name},
            {"created_ms", s.created_ms},
            {"last_seen_ms", s.last_seen_ms},
            {"expires_ms", s.expires_ms},
            {"client", s.client},
            {"user_agent", s.user_agent},
            {"current", s.token_hash == asking.token_hash}};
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
    r.add(V::put, "/api/users/{name}/role", Access::Admin, ctx_.handler(*this, &AccessApi::setRole));
    r.add(V::get, "/api/sessions", Access::Admin, ctx_.handler(*this, &AccessApi::listSessions));
    r.add(V::get, "/api/auth/sessions", Access::Viewer, ctx_.handler(*this, &AccessApi::listOwnSessions));
    r.add(V::delete_, "/api/sessions/{id}", Access::Viewer, ctx_.handler(*this, &AccessApi::endSession));
    r.add(V::post, "/api/auth/sessions/end-others", Access::Viewer, ctx_.handler(*this, &AccessApi::endOtherSessions));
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
    auto outcome = ctx_.auth().setup(user, password, code, ctx.client, Authenticator::Clock::now(), userAgent(ctx));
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
    auto outcome = ctx_.auth().login(user, password, ctx.client, Authenticator::Clock::now(), userAgent(ctx));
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
        list.push_back({{"user", u.name},
                        {"role", server::userRoleName(u.role)},
                        {"created_ms", u.created_ms},
                        {"updated_ms", u.updated_ms}});
    return jsonResponse({{"users", list}});
}

Response AccessApi::setRole(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto role_name = stringField(*body, "role");
    if (!role_name) return ctx_.fromError(role_name.error());
    const auto role = server::parseUserRole(*role_name);
    if (!role) return errorResponse(http::status::bad_request, "role: admin or viewer");
    const std::string& name = ctx.param("name");
    auto existing = ctx_.backend().store->user(name);
    if (!existing) return ctx_.fromError(existing.error());
    if (!*existing) return errorResponse(http::status::not_found, "no user '" + logText(name, 64) + "'");
    if ((*existing)->role == *role) return ok({{"ok", true}, {"role", *role_name}, {"changed", false}});
    if (auto s = ctx_.backend().store->setUserRole(name, *role); !s) {
        if (s.error().message.find("last admin") != std::string::npos)
            return errorResponse(http::status::conflict, s.error().message);
        return ctx_.fromError(s.error());
    }
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' made '" + name + "' " + *role_name + " (was " +
                                             server::userRoleName((*existing)->role) + ")");
    return ok({{"ok", true}, {"role", *role_name}, {"changed", true}});
}

Response AccessApi::listSessions(RequestContext& ctx) {
    const auto* user = ctx.queryValue("user");
    auto list = ctx_.backend().store->sessions(user ? *user : "", ctx_.auth().sessionNowMs());
    if (!list) return ctx_.fromError(list.error());
    json out = json::array();
    for (const auto& s : *list)
        out.push_back(sessionJson(s, *ctx.principal));
    return jsonResponse({{"sessions", out}});
}

Response AccessApi::listOwnSessions(RequestContext& ctx) {
    auto list = ctx_.backend().store->sessions(ctx.principal->user, ctx_.auth().sessionNowMs());
    if (!list) return ctx_.fromError(list.error());
    json out = json::array();
    for (const auto& s : *list)
        out.push_back(sessionJson(s, *ctx.principal));
    return jsonResponse({{"sessions", out}});
}

// An admin ends any session, anyone else only their own: another user's id is answered as an
// unknown one (404), so that a viewer learns nothing of other sessions.
Response AccessApi::endSession(RequestContext& ctx) {
    const Principal& me = *ctx.principal;
    const bool admin = me.role == server::UserRole::Admin;
    auto list = ctx_.backend().store->sessions(admin ? "" : me.user, ctx_.auth().sessionNowMs());
    if (!list) return ctx_.fromError(list.error());
    const std::string& id = ctx.param("id");
    const auto found = std::find_if(list->begin(), list->end(), [&](const auto& s) { return s.id == id; });
    if (found == list->end()) return errorResponse(http::status::not_found, "no such session (it may have ended)");
    if (auto s = ctx_.backend().store->deleteSessionById(id); !s) {
        if (s.error().code == Error::Code::InvalidArgument)
            return errorResponse(http::status::not_found, "no such session (it may have ended)");
        return ctx_.fromError(s.error());
    }
    const bool current = found->token_hash == me.token_hash;
    const std::string whose =
        found->user_name == me.user ? "their own session" : "a session of '" + found->user_name + "'";
    ctx_.audit(server::EventLevel::Info, "'" + me.user + "' ended " + whose + (current ? " (this one)" : "") +
                                             " logged in from " +
                                             (found->client.empty() ? "an address not recorded" : found->client));
    return ok({{"ok", true}, {"current", current}});
}

Response AccessApi::endOtherSessions(RequestContext& ctx) {
    const Principal& me = *ctx.principal;
    auto ended = ctx_.backend().store->deleteOtherSessions(me.user, me.token_hash);
    if (!ended) return ctx_.fromError(ended.error());
    ctx_.audit(server::EventLevel::Info,
               "'" + me.user + "' ended their other sessions (" + std::to_string(*ended) + ") from " + ctx.client);
    return ok({{"ok", true}, {"ended", *ended}});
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
