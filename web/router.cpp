#include "web/router.hpp"

#include <algorithm>
#include <cctype>

#include <boost/beast/http/field.hpp>

#include "core/common/bounded_json.hpp"

namespace fima::web {
namespace {

std::vector<std::string> splitPath(std::string_view path) {
    std::vector<std::string> out;
    std::size_t start = 1;
    while (start <= path.size()) {
        const auto end = path.find('/', start);
        out.emplace_back(path.substr(start, end == std::string_view::npos ? std::string_view::npos : end - start));
        if (end == std::string_view::npos) break;
        start = end + 1;
    }
    return out;
}

bool isStateChanging(http::verb v) {
    return v == http::verb::post || v == http::verb::put || v == http::verb::patch || v == http::verb::delete_;
}

// Origin "http://host:port" against the Host header "host:port".
// (The Host itself was checked against the reader's addresses and names before: HttpServer.)
bool originMatchesHost(std::string_view origin, std::string_view host) {
    std::string_view rest;
    if (origin.rfind("http://", 0) == 0) {
        rest = origin.substr(7);
    } else if (origin.rfind("https://", 0) == 0) {
        rest = origin.substr(8);
    } else {
        return false; // "null" (a sandboxed or file page) and other schemes
    }
    if (host.empty() || rest.size() != host.size()) return false;
    const auto lower = [](char c) { return static_cast<char>(std::tolower(static_cast<unsigned char>(c))); };
    return std::equal(rest.begin(), rest.end(), host.begin(), [&](char a, char b) { return lower(a) == lower(b); });
}

} // namespace

const std::string& RequestContext::param(std::string_view name) const {
    static const std::string kEmpty;
    const auto it = params.find(name);
    return it == params.end() ? kEmpty : it->second;
}

const std::string* RequestContext::queryValue(std::string_view name) const {
    const auto it = query.find(name);
    return it == query.end() ? nullptr : &it->second;
}

Expected<nlohmann::json> RequestContext::json() const {
    if (request.body().empty()) return invalidArgument("malformed JSON: the body is empty");
    // Within the limits before anything is built (core/common/bounded_json.hpp): nested at most
    // 64 deep, 16 MiB (no route takes more), 1 Mi values, 1 MiB a string. So no body can make
    // a handler's copy or dump() of it recurse past the stack.
    return parseBoundedJson(request.body());
}

void Router::add(http::verb method, const std::string& pattern, Access access, Handler handler,
                 std::size_t body_limit) {
    routes_.push_back({method, splitPath(pattern), access, std::move(handler), body_limit});
}

std::vector<Router::RouteInfo> Router::routes() const {
    std::vector<RouteInfo> out;
    out.reserve(routes_.size());
    for (const Route& r : routes_) {
        std::string pattern;
        for (const auto& segment : r.segments)
            pattern += "/" + segment;
        out.push_back({r.method, pattern.empty() ? "/" : pattern, r.access});
    }
    return out;
}

std::optional<Router::Target> Router::parseTarget(std::string_view target) {
    if (target.empty() || target.front() != '/') return std::nullopt;
    const auto q = target.find('?');
    const std::string_view raw_path = target.substr(0, q);
    Target t;
    t.segments = splitPath(raw_path);
    std::string decoded_path;
    for (auto& segment : t.segments) {
        // Each segment decodes alone, so an encoded '/' stays inside its segment.
        auto d = percentDecode(segment, false);
        if (!d || *d == ".." || *d == "." || d->find('\\') != std::string::npos) return std::nullopt;
        segment = std::move(*d);
        decoded_path += "/" + segment;
    }
    t.path = decoded_path.empty() ? "/" : decoded_path;
    if (q != std::string_view::npos) {
        auto query = parseQuery(target.substr(q + 1));
        if (!query) return std::nullopt;
        t.query = std::move(*query);
    }
    return t;
}

bool Router::matches(const Route& route, const Target& target,
                     std::map<std::string, std::string, std::less<>>* params) {
    if (route.segments.size() != target.segments.size()) return false;
    for (std::size_t i = 0; i < route.segments.size(); ++i) {
        const std::string& pattern = route.segments[i];
        if (pattern.size() > 2 && pattern.front() == '{' && pattern.back() == '}') {
            if (target.segments[i].empty()) return false;
            if (params) (*params)[pattern.substr(1, pattern.size() - 2)] = target.segments[i];
        } else if (pattern != target.segments[i]) {
            return false;
        }
    }
    return true;
}

std::size_t Router::bodyLimit(http::verb method, std::string_view target) const {
    const auto t = parseTarget(target);
    if (!t) return kDefaultBodyLimit;
    for (const Route& r : routes_) {
        if (r.method == method && matches(r, *t, nullptr)) return r.body_limit;
    }
    return kDefaultBodyLimit;
}

std::optional<Response> Router::refuseAccess(Access access, const std::optional<Principal>& who) const {
    if (access == Access::Public) return std::nullopt;
    if (!who) return errorResponse(http::status::unauthorized, "log in first");
    if (access == Access::Admin && who->role != server::UserRole::Admin)
        return errorResponse(http::status::forbidden, "only an admin may do this");
    return std::nullopt;
}

std::optional<Response> Router::refuseRequest(const Route& route, const Request& request,
                                              const std::optional<Principal>& who) const {
    if (auto refusal = refuseAccess(route.access, who)) return refusal;
    const http::verb method = request.method();
    const auto origin = request[http::field::origin];
    if (isStateChanging(method)) {
        if (!origin.empty() && !originMatchesHost(origin, request[http::field::host]))
            return errorResponse(http::status::forbidden, "cross-site request refused (Origin is not this reader)");
        if (who) {
            if (!constantTimeEquals(request[kCsrfHeader], who->csrf_token))
                return errorResponse(http::status::forbidden, "missing or wrong CSRF token (X-CSRF-Token header)");
        } else if (request[http::field::content_type].find("application/json") == std::string_view::npos) {
            return errorResponse(http::status::unsupported_media_type, "the body must be application/json");
        }
    }
    return std::nullopt;
}

const Router::Route* Router::findRoute(const Target& target, http::verb method, bool* path_known,
                                       std::map<std::string, std::string, std::less<>>* params) const {
    for (const Route& r : routes_) {
        if (!matches(r, target, nullptr)) continue;
        if (path_known) *path_known = true;
        if (r.method == method) {
            if (params) static_cast<void>(matches(r, target, params));
            return &r;
        }
    }
    return nullptr;
}

std::optional<Response> Router::admit(const Request& header, std::optional<Principal>* who) const {
    *who = std::nullopt;
    const auto target = parseTarget(header.target());
    if (!target) return std::nullopt; // handle() answers it (404), the body bounded by the default limit
    const http::verb method = header.method() == http::verb::head ? http::verb::get : header.method();
    const Route* route = findRoute(*target, method, nullptr, nullptr);
    if (!route) return std::nullopt;
    *who = auth_.authenticate(header);
    return refuseRequest(*route, header, *who);
}

Response Router::handle(const Request& request, const std::string& client,
                        const std::optional<Principal>* admitted) const {
    auto target = parseTarget(request.target());
    if (!target) return errorResponse(http::status::not_found, "no such path");
    bool path_known = false;
    RequestContext ctx{request, target->path, {}, std::move(target->query), std::nullopt, client};
    const http::verb method = request.method() == http::verb::head ? http::verb::get : request.method();
    const Route* route = findRoute(*target, method, &path_known, &ctx.params);
    if (!route) {
        if (path_known) return errorResponse(http::status::method_not_allowed, "method not allowed here");
        const bool api = ctx.path == "/api" || ctx.path.rfind("/api/", 0) == 0;
        if (!api && static_handler_ && method == http::verb::get) return static_handler_(ctx);
        return errorResponse(http::status::not_found, "no such path");
    }
    ctx.principal = admitted != nullptr ? *admitted : auth_.authenticate(request);
    if (auto refusal = refuseRequest(*route, request, ctx.principal)) return *refusal;
    try {
        return route->handler(ctx);
    } catch (const nlohmann::json::exception& e) {
        // A field of the body read as another type ("type must be boolean, but is string"):
        // the client's to fix, in nlohmann's words without its error id.
        std::string_view what = e.what();
        if (const auto id_end = what.find("] "); !what.empty() && what.front() == '[' && id_end != what.npos)
            what.remove_prefix(id_end + 2);
        return errorResponse(http::status::bad_request, "bad request: " + std::string(what));
    } catch (const std::exception&) {
        // Never the exception's text (a path, SQL, a library's words): WebApi's handlers log
        // theirs before it gets here; this is the last line for any other.
        return errorResponse(http::status::internal_server_error, "internal error; see the event log");
    }
}

std::variant<Principal, Response> Router::authorizeUpgrade(const Request& request) const {
    auto target = parseTarget(request.target());
    if (!target) return errorResponse(http::status::not_found, "no such path");
    const Route* route = findRoute(*target, http::verb::get, nullptr, nullptr);
    if (!route) return errorResponse(http::status::not_found, "no such path");
    // A browser sends its page's Origin with every WebSocket (which no same-origin policy guards):
    // a page of another site or port must not read the live view with the user's cookie.
    const auto origin = request[http::field::origin];
    if (!origin.empty() && !originMatchesHost(origin, request[http::field::host]))
        return errorResponse(http::status::forbidden, "cross-site WebSocket refused (Origin is not this reader)");
    auto who = auth_.authenticate(request);
    if (auto refusal = refuseAccess(route->access == Access::Public ? Access::Viewer : route->access, who))
        return *refusal;
    return *who;
}

} // namespace fima::web
