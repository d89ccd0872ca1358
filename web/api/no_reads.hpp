// The no-read images (docs/http-api.md "No-read images"): each camera's last frames that gave no
// read or no valid pose, as server/pipeline/no_read_buffer.hpp keeps them: the list, each frame's
// image (PNG, lossless; with ?overlay=1 the detections and the reason drawn on it), its thumbnail
// (JPEG) and its result (JSON), and the clearing of a camera's list (admin).
// Thread-safety: thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <string>

#include "server/pipeline/no_read_buffer.hpp"
#include "web/api/api_context.hpp"

namespace fima::web {

// Frame `f`'s image with its overlay: every pattern's outline and sub-markers, every ArUco and
// Data Matrix decoded, and a band with the camera, frame number and reason; a colour PNG.
// Errors: an image that does not decode.
[[nodiscard]] Expected<std::string> noReadOverlayPng(const server::NoReadFrame& f);

class NoReadsApi {
  public:
    // `buffer` may be null (the buffer is off): the list is empty and says so.
    NoReadsApi(ApiContext& ctx, server::NoReadBuffer* buffer) : ctx_(ctx), buffer_(buffer) {}
    void addRoutes(Router& router);

  private:
    Response list(RequestContext& ctx);
    Response file(RequestContext& ctx);
    Response clear(RequestContext& ctx);

    ApiContext& ctx_;
    server::NoReadBuffer* buffer_;
};

} // namespace fima::web
