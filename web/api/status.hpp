// The service's status, the latest result and the live view's socket path (docs/http-api.md "Status").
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
    Response latestResult(RequestContext& ctx);
    Response liveSocket(RequestContext& ctx);

    ApiContext& ctx_;
};

} // namespace fima::web
