#include "web/web_api.hpp"

#include "web/static_assets.hpp"

namespace fima::web {

WebApi::WebApi(WebBackend backend, Authenticator& auth) : ctx_(std::move(backend), auth) {}

void WebApi::addRoutes(Router& r) {
    access_.addRoutes(r);
    status_.addRoutes(r);
    settings_.addRoutes(r);
    calibrations_.addRoutes(r);
    markers_.addRoutes(r);
    events_.addRoutes(r);
    backup_.addRoutes(r);
    r.setStaticHandler([](RequestContext& ctx) { return staticAssetResponse(ctx.path); });
}

} // namespace fima::web
