// The web UI's listener (Boost.Beast): HTTP/1.1 and WebSocket on one port.
//
//   acceptor (its strand) --accept--> HttpSession (a strand per connection)
//       read header (timeout) -> body limit of the route (413 past it) -> read body (timeout)
//       -> a WebSocket upgrade of a live route: WebSocketSession (same strand), a LiveView viewer
//       -> else the Router on the worker pool (handlers may touch the store, render a PDF or run
//          a calibration: never on the io_context's thread), the response back on the strand
//
// Sessions live as long as an asynchronous operation holds them (shared_from_this), as in
// Beast's advanced server example. Every read has a deadline (read_timeout: a client that sends
// a header or body slower than that is closed); every write too. A WebSocket viewer keeps at most
// viewer_queue messages: when a new one arrives with the queue full, the oldest goes (counted in
// stats().frames_dropped): a slow viewer skips frames, it never slows the pipeline or others. It is
// written at most viewer_window messages it has not acknowledged (each message it sends
// acknowledges one; one that comes with nothing unacknowledged counts for nothing, so a viewer
// cannot bank them).
// Beyond max_connections a new connection is answered 503 and closed.
//
// Threads: the given io_context (any number of threads may run it) and the server's own worker
// pool (worker_threads) for handlers. stop() closes the acceptor and every session, then joins
// the pool; call it before the Router, the LiveView or the io_context go away.
// Thread-safety: thread-safe (start, stop, stats, localEndpoint from any thread).
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string_view>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>

#include "core/common/expected.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"

namespace fima::web {

struct HttpServerOptions {
    std::chrono::milliseconds read_timeout{15'000};    // a whole request (header and body), and idle keep-alive
    std::chrono::milliseconds write_timeout{15'000};   // a whole response
    std::size_t header_limit = std::size_t{16} * 1024; // bytes of request line and headers (431 past it)
    std::size_t max_connections = 64;
    std::size_t viewer_queue = 2; // live-view messages queued per viewer before its oldest drops
    // Live-view messages written to a viewer that it has not acknowledged yet (each message a viewer
    // sends acknowledges one): past it, frames wait in the queue above, so a viewer that draws
    // slowly gets fewer, newer frames instead of a backlog in the sockets' buffers. At least 1.
    std::size_t viewer_window = 2;
    // A live-view WebSocket from which nothing (not even the answer to a ping, which browsers send
    // by themselves) came for this long is closed; it is pinged at half of it.
    std::chrono::milliseconds websocket_idle_timeout{20'000};
    int worker_threads = 2;
};

struct HttpServerStats {
    std::uint64_t connections = 0;    // accepted
    std::uint64_t refused = 0;        // beyond max_connections
    std::uint64_t requests = 0;       // HTTP requests answered
    std::uint64_t too_large = 0;      // 413s
    std::uint64_t timeouts = 0;       // sessions closed for a read or write deadline
    std::uint64_t frames_sent = 0;    // live-view messages written to viewers
    std::uint64_t frames_dropped = 0; // live-view messages a slow viewer skipped
    std::size_t active = 0;           // open HTTP and WebSocket sessions
    std::size_t viewers = 0;          // open WebSocket sessions
};

namespace detail {
struct HttpServerState;
}

// One response of answerBytes, as the server writes it; `head`: it answers a HEAD (so no body
// follows its header, whatever its Content-Length says).
struct HttpExchange {
    Response response;
    bool head = false;
};

// What the server answers a connection that sends `bytes` and then closes its side, with the
// session's steps as functions of bytes: each request parsed with options.header_limit and its
// route's body limit, refused (400, 413, 431) or answered by the router (inline, client
// 127.0.0.1), until a response closes the connection, the bytes end, or a WebSocket upgrade is
// granted (`live`: there is a live view) or refused. No response for a request cut short (the
// session closes then too). For the unit tests and the fuzzer (tests/fuzz/fuzz_http_request.cpp);
// HttpServer runs the same steps asynchronously.
[[nodiscard]] std::vector<HttpExchange> answerBytes(const Router& router, std::string_view bytes,
                                                    const HttpServerOptions& options = {}, bool live = true);

class HttpServer {
  public:
    // `live` may be null (no live view: upgrades are refused with 404).
    HttpServer(boost::asio::io_context& io, const Router& router, LiveView* live,
               boost::asio::ip::tcp::endpoint endpoint, HttpServerOptions options = {});
    ~HttpServer(); // stop()
    HttpServer(const HttpServer&) = delete;
    HttpServer& operator=(const HttpServer&) = delete;
    HttpServer(HttpServer&&) = delete;
    HttpServer& operator=(HttpServer&&) = delete;

    // Binds and listens (port 0: any free one), then accepts on the io_context. Errors: the
    // address cannot be bound (in use, not local), start called twice.
    [[nodiscard]] Status start();
    void stop();
    [[nodiscard]] boost::asio::ip::tcp::endpoint localEndpoint() const;
    [[nodiscard]] HttpServerStats stats() const;

  private:
    std::shared_ptr<detail::HttpServerState> state_;
};

} // namespace fima::web
