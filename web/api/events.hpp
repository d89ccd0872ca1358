// The event log: filtered pages and exports (docs/http-api.md "Events").
// Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

#include "web/api/api_context.hpp"

namespace fima::web {

class EventsApi {
  public:
    explicit EventsApi(ApiContext& ctx) : ctx_(ctx) {}
    void addRoutes(Router& router);

  private:
    Response listEvents(RequestContext& ctx);
    Response exportEvents(RequestContext& ctx);

    ApiContext& ctx_;
};

} // namespace fima::web
