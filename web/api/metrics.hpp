// GET /metrics: the reader's metrics in the Prometheus text format (docs/http-api.md "Metrics",
// docs/fleet.md "Prometheus"). No session and no CSRF token (a scraper has neither); off with
// metrics.enabled false (404); with metrics.token set, the request must carry
// `Authorization: Bearer <token>` (compared in constant time; 401 with WWW-Authenticate else).
// A scrape is no login: it never touches the login back-off; a refused one is logged once a
// minute per client address. The settings apply live (settingsChanged).
// Thread-safety: thread-safe (the access settings under one mutex); handlers run on the HTTP
// server's worker threads.
#pragma once

#include <mutex>
#include <optional>
#include <string>

#include "web/api/api_context.hpp"
#include "web/event_throttle.hpp"

namespace fima::web {

struct MetricsAccess {
    bool enabled = true;
    std::string token; // empty: no token asked
};

// The header checks of a scrape, alone: null when `request` may have the metrics, else the answer
// (404 when off; 401 with WWW-Authenticate for a missing, malformed or wrong token; 400 for a
// query string, which /metrics does not take).
[[nodiscard]] std::optional<Response> refuseScrape(const Request& request, const MetricsAccess& access);

class MetricsApi {
  public:
    explicit MetricsApi(ApiContext& ctx); // reads metrics.enabled and metrics.token from the store
    void addRoutes(Router& router);
    // Settings were stored: the metrics.* keys among them apply from the next scrape.
    void settingsChanged(const server::SettingMap& changed);

  private:
    Response scrape(RequestContext& ctx);
    [[nodiscard]] MetricsAccess access() const;

    ApiContext& ctx_;
    mutable std::mutex mutex_; // guards access_
    MetricsAccess access_;
    EventThrottle refusals_; // refused scrapes logged once a minute per client address
};

} // namespace fima::web
