// The marker registry (list, add, change, delete, CSV import) and the printable markers and calibration boards
// (docs/http-api.md "Markers"). Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

#include "web/api/api_context.hpp"

namespace fima::web {

class MarkersApi {
  public:
    explicit MarkersApi(ApiContext& ctx) : ctx_(ctx) {}
    void addRoutes(Router& router);

  private:
    Response listMarkers(RequestContext& ctx);
    Response addMarker(RequestContext& ctx);
    Response importMarkers(RequestContext& ctx);
    Response updateMarker(RequestContext& ctx);
    Response deleteMarker(RequestContext& ctx);
    Response renderMarker(RequestContext& ctx);
    Response renderBoard(RequestContext& ctx);

    ApiContext& ctx_;
};

} // namespace fima::web
