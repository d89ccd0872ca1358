#include "web/api/metrics.hpp"

#include <algorithm>
#include <cctype>

#include "web/password_hash.hpp"

namespace fima::web {
namespace {

namespace setting = server::setting;

// The longest Authorization value looked at: "Bearer " and a 128-byte token, with room to spare.
constexpr std::size_t kMaxAuthorization = 512;
constexpr std::string_view kRealm = "Bearer realm=\"fima-reader metrics\"";

Response unauthorized(std::string_view message, bool invalid_token) {
    Response res = errorResponse(http::status::unauthorized, message);
    res.set(http::field::www_authenticate,
            invalid_token ? std::string(kRealm) + ", error=\"invalid_token\"" : std::string(kRealm));
    return res;
}

MetricsAccess accessFrom(const server::Store& store) {
    MetricsAccess a;
    a.enabled = store.get(setting::kMetricsEnabled);
    a.token = store.get(setting::kMetricsToken);
    return a;
}

} // namespace

std::optional<Response> refuseScrape(const Request& request, const MetricsAccess& access) {
    if (!access.enabled)
        return errorResponse(http::status::not_found, "metrics are off on this reader (metrics.enabled)");
    if (request.target().find('?') != std::string_view::npos)
        return errorResponse(http::status::bad_request, "/metrics takes no query parameters");
    if (access.token.empty()) return std::nullopt;
    const auto [first, last] = request.equal_range(http::field::authorization);
    if (first == last) return unauthorized("a bearer token is required (Authorization: Bearer <metrics.token>)", false);
    if (std::next(first) != last) return unauthorized("one Authorization header, not several", true);
    const std::string_view value = trimOws(first->value());
    const auto space = value.find(' ');
    if (value.size() > kMaxAuthorization || space == std::string_view::npos ||
        !equalsFolded(value.substr(0, space), "Bearer"))
        return unauthorized("the Authorization header must be 'Bearer <token>'", true);
    const std::string_view token = trimOws(value.substr(space + 1));
    // Hashes of equal length compared in constant time: neither the token's length nor its
    // first differing byte shows in the answer's time.
    if (!constantTimeEquals(sha256Hex(token), sha256Hex(access.token)))
        return unauthorized("wrong metrics token", true);
    return std::nullopt;
}

MetricsApi::MetricsApi(ApiContext& ctx) : ctx_(ctx), access_(accessFrom(ctx.store())) {}

void MetricsApi::addRoutes(Router& r) {
    r.add(http::verb::get, "/metrics", Access::Public, ctx_.handler(*this, &MetricsApi::scrape));
}

void MetricsApi::settingsChanged(const server::SettingMap& changed) {
    if (!server::holds(changed, setting::kMetricsEnabled) && !server::holds(changed, setting::kMetricsToken)) return;
    MetricsAccess a = accessFrom(ctx_.store());
    const std::lock_guard lock(mutex_);
    access_ = std::move(a);
}

MetricsAccess MetricsApi::access() const {
    const std::lock_guard lock(mutex_);
    return access_;
}

Response MetricsApi::scrape(RequestContext& ctx) {
    if (auto refusal = refuseScrape(ctx.request, access())) {
        if (refusal->result() == http::status::unauthorized) {
            if (const auto held = refusals_.admit(ctx.client, EventThrottle::Clock::now())) {
                ctx_.audit(server::EventLevel::Warning,
                           "refused a metrics scrape from " + ctx.client + ": " +
                               (ctx.request.count(http::field::authorization) == 0 ? "no token" : "a wrong token") +
                               (*held > 0 ? "; " + std::to_string(*held) + " more refused before it, not logged each"
                                          : std::string()));
            }
        }
        return *refusal;
    }
    if (!ctx_.backend().metrics) return errorResponse(http::status::not_found, "this reader serves no metrics");
    auto metrics = ctx_.backend().metrics();
    if (!metrics) return ctx_.fromError(Error{Error::Code::Internal, "metrics: " + metrics.error().message});
    auto text = renderReaderMetrics(*metrics);
    if (!text) return ctx_.fromError(Error{Error::Code::Internal, "metrics: " + text.error().message});
    Response res{http::status::ok, 11};
    res.set(http::field::content_type, kMetricsContentType);
    res.set(http::field::cache_control, "no-store");
    res.body() = std::move(*text);
    res.prepare_payload();
    return res;
}

} // namespace fima::web
