// The REST API of docs/http-api.md: one resource per file of web/api/ (access, status, settings
// with the camera's format, calibrations with the wizard, markers, events, backup, no-read images,
// the Prometheus metrics),
// each a class whose handlers are functions from a RequestContext to a Response, registered on a
// Router with their access level and body limit. They share an ApiContext (web/api/api_context.hpp): what
// the API reads and changes comes in through WebBackend: the store (settings, calibrations,
// markers, events, counters, users), the result bus (the latest result, frames for the
// calibration wizard), and the service's hooks (its live status; applying stored settings that
// take effect without a restart). Every input is checked (bad input: 400 with {"error": why};
// nothing stored changes).
// Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include "web/api/access.hpp"
#include "web/api/api_context.hpp"
#include "web/api/backup.hpp"
#include "web/api/calibrations.hpp"
#include "web/api/events.hpp"
#include "web/api/markers.hpp"
#include "web/api/metrics.hpp"
#include "web/api/no_reads.hpp"
#include "web/api/settings.hpp"
#include "web/api/status.hpp"
#include "web/authenticator.hpp"
#include "web/router.hpp"

namespace fima::web {

class WebApi {
  public:
    // `no_reads`: the no-read image buffer (may be null: off); it outlives this.
    WebApi(WebBackend backend, Authenticator& auth, server::NoReadBuffer* no_reads = nullptr);

    // Every endpoint of docs/http-api.md, and the static assets for other paths.
    void addRoutes(Router& router);

  private:
    ApiContext ctx_; // before the resources, which keep a reference to it
    AccessApi access_{ctx_};
    StatusApi status_{ctx_};
    SettingsApi settings_{ctx_};
    CalibrationsApi calibrations_{ctx_};
    MarkersApi markers_{ctx_};
    EventsApi events_{ctx_};
    BackupApi backup_{ctx_};
    NoReadsApi no_reads_;
    MetricsApi metrics_{ctx_}; // GET /metrics; its settings apply live (the backend's apply_settings)
};

} // namespace fima::web
