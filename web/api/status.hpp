// The service's status, the camera list, the latest result of each camera and the live view's
// socket path (docs/http-api.md "Status, results, live view").
// Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

#include "web/api/api_context.hpp"

namespace fima::web {

class StatusApi {
  public:
    explicit StatusApi(ApiContext& ctx) : ctx_(ctx) {}
    void addRoutes(Router& router);

  private:
    Response status(RequestContext& ctx);
    Response cameras(RequestContext& ctx);
    Response latestResult(RequestContext& ctx);
    Response liveSocket(RequestContext& ctx);

    ApiContext& ctx_;
};

} // namespace fima::web
