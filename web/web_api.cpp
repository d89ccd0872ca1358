#include "web/web_api.hpp"

#include "web/static_assets.hpp"

namespace fima::web {

namespace {

// The metrics.* settings stored live go to the metrics route (`metrics`), not to the service: it
// has nothing to apply, and its log of live settings would show the token.
WebBackend withMetricsSettings(WebBackend b, std::function<void(const server::SettingMap&)> metrics) {
    b.apply_settings = [inner = std::move(b.apply_settings),
                        metrics = std::move(metrics)](int camera, const server::SettingMap& changed) {
        server::SettingMap rest;
        for (const auto& [key, value] : changed)
            if (!key.starts_with("metrics.")) rest.emplace(key, value);
        if (rest.size() != changed.size()) metrics(changed);
        if (inner && !rest.empty()) inner(camera, rest);
    };
    return b;
}

} // namespace

WebApi::WebApi(WebBackend backend, Authenticator& auth, server::NoReadBuffer* no_reads)
    : ctx_(
          withMetricsSettings(std::move(backend), [this](const server::SettingMap& c) { metrics_.settingsChanged(c); }),
          auth),
      no_reads_(ctx_, no_reads) {}

void WebApi::addRoutes(Router& r) {
    access_.addRoutes(r);
    status_.addRoutes(r);
    settings_.addRoutes(r);
    calibrations_.addRoutes(r);
    markers_.addRoutes(r);
    events_.addRoutes(r);
    backup_.addRoutes(r);
    no_reads_.addRoutes(r);
    metrics_.addRoutes(r);
    r.setStaticHandler([](RequestContext& ctx) { return staticAssetResponse(ctx.path); });
}

} // namespace fima::web
