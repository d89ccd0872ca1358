// A backup of settings, calibrations and registry, and its restore (docs/http-api.md "Backup").
// Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

#include "web/api/api_context.hpp"

namespace fima::web {

class BackupApi {
  public:
    explicit BackupApi(ApiContext& ctx) : ctx_(ctx) {}
    void addRoutes(Router& router);

  private:
    Response backup(RequestContext& ctx);
    Response restore(RequestContext& ctx);

    ApiContext& ctx_;
};

} // namespace fima::web
