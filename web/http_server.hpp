// The web UI's listener (Boost.Beast): HTTP/1.1 and WebSocket on one port.
//
//   acceptor (its strand) --accept--> admission (max_connections overall, max_per_address per
//       client address: 503 past either) --> HttpSession (a strand per connection)
//       read header (header_timeout) -> the header's own checks (checkRequestHeader: framing,
//       Host) -> the route's access (Router::admit: session, CSRF, Origin) -> the route's body
//       limit (413 past it) -> a share of body_budget (503 when the server holds that much
//       already) -> read body (read_timeout)
//       -> a WebSocket upgrade of a live route: its camera (?camera=K, 1..N: 400 else,
//          liveViewCamera), then WebSocketSession (same strand, same connection slot), a LiveView
//          viewer of that camera (max_viewers overall, max_viewers_per_session)
//       -> else the Router on the worker pool (handlers may touch the store, render a PDF or run
//          a calibration: never on the io_context's thread), the response back on the strand
// With HTTPS (options.tls), a TlsDetector comes between admission and the session: the first bytes
// (within header_timeout) say a TLS ClientHello, then the same HttpSession runs over
// beast::ssl_stream after its handshake (the live view's WebSocket too: wss), or plain HTTP, then
// an HttpSession that only answers httpsRedirect.
// Every refusal before the body is read closes the connection with the body unread, so no client
// makes the server hold a body it will not use: an unauthenticated client never gets more than
// the header limit of memory, and every client together never more than body_budget of bodies.
//
// Sessions live as long as an asynchronous operation holds them (shared_from_this), as in
// Beast's advanced server example. Every read has a deadline (header_timeout for a header, and
// for the idle time between keep-alive requests; read_timeout for a whole request), every write
// too. A WebSocket viewer keeps at most viewer_queue messages: when a new one arrives with the
// queue full, the oldest goes (counted in stats().frames_dropped): a slow viewer skips frames, it
// never slows the pipeline or others. It is written at most viewer_window messages it has not
// acknowledged (each message it sends acknowledges one; one that comes with nothing
// unacknowledged counts for nothing, so a viewer cannot bank them).
//
// Threads: the given io_context (any number of threads may run it) and the server's own worker
// pool (worker_threads) for handlers. stop() closes the acceptor and every session, then joins
// the pool; call it before the Router, the LiveView or the io_context go away.
// Thread-safety: thread-safe (start, stop, stats, localEndpoint from any thread).
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>

namespace boost::asio::ssl {
class context;
}

#include "core/common/expected.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"

namespace fima::web {

struct HttpServerOptions {
    // From the connection (or the end of the previous response) to the end of a request's header:
    // a client that is slower, or idles longer between keep-alive requests, is closed.
    std::chrono::milliseconds header_timeout{5'000};
    std::chrono::milliseconds read_timeout{15'000};    // a whole request (header and body)
    std::chrono::milliseconds write_timeout{15'000};   // a whole response
    std::size_t header_limit = std::size_t{16} * 1024; // bytes of request line and headers (431 past it)
    std::size_t max_connections = 64;                  // HTTP and WebSocket together
    // Open connections from one client address; not for 127.0.0.1 and ::1, where a TLS proxy on the
    // reader itself comes from for all its clients.
    std::size_t max_per_address = 16;
    std::size_t max_viewers = 16;            // live-view WebSockets in all
    std::size_t max_viewers_per_session = 4; // live-view WebSockets of one login session
    // Bytes of request bodies being read or handled at once, over every connection: a request
    // whose body (its Content-Length, or its route's limit when chunked) does not fit beside the
    // others is answered 503 with Retry-After, before its body is read.
    std::size_t body_budget = std::size_t{64} * 1024 * 1024;
    // Names the Host header may carry besides the address the client connected to (and
    // "localhost" on a loopback address): the names the plant's DNS or a TLS proxy gives the
    // reader. Anything else is refused (400), which stops DNS rebinding.
    std::vector<std::string> host_names;
    std::size_t viewer_queue = 2; // live-view messages queued per viewer before its oldest drops
    // Live-view messages written to a viewer that it has not acknowledged yet (each message a viewer
    // sends acknowledges one): past it, frames wait in the queue above, so a viewer that draws
    // slowly gets fewer, newer frames instead of a backlog in the sockets' buffers. At least 1.
    std::size_t viewer_window = 2;
    // A live-view WebSocket from which nothing (not even the answer to a ping, which browsers send
    // by themselves) came for this long is closed; it is pinged at half of it.
    std::chrono::milliseconds websocket_idle_timeout{20'000};
    int worker_threads = 2;
    // HTTPS (docs/security.md "HTTPS"; web/tls_certificate.hpp makes it): null, plain HTTP. Else
    // each connection's first bytes decide: a TLS ClientHello is served over TLS (its handshake
    // within header_timeout of the connection, every limit above as over TCP, each response with
    // HSTS and its cookies Secure), anything else gets httpsRedirect. A connection past
    // max_connections or max_per_address is closed without a word (no 503 a TLS client could read).
    std::shared_ptr<boost::asio::ssl::context> tls;
};

struct HttpServerStats {
    std::uint64_t connections = 0;    // accepted
    std::uint64_t refused = 0;        // beyond max_connections or max_per_address
    std::uint64_t requests = 0;       // HTTP requests answered
    std::uint64_t too_large = 0;      // 413s
    std::uint64_t rejected = 0;       // refused at the header: framing, Host, access, the body budget
    std::uint64_t timeouts = 0;       // sessions closed for a read or write deadline
    std::uint64_t frames_sent = 0;    // live-view messages written to viewers
    std::uint64_t frames_dropped = 0; // live-view messages a slow viewer skipped
    std::size_t active = 0;           // open HTTP and WebSocket sessions
    std::size_t viewers = 0;          // open WebSocket sessions
    std::uint64_t tls_failed = 0;     // HTTPS: handshakes that failed or timed out
    std::uint64_t redirected = 0;     // HTTPS: plain-HTTP requests redirected to HTTPS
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

// Where a connection arrived: the address the client connected to (its Host must name it, or a
// configured name) and the client's own address.
struct ConnectionInfo {
    std::string local_address = "127.0.0.1";
    bool local_is_loopback = true;
    std::string client = "127.0.0.1";
};

// The checks of a request's header alone (RFC 9112), before its route is looked at: null when it
// passes, else the 400 to answer (and close) for a Transfer-Encoding other than "chunked", one
// with a Content-Length beside it, no Host or more than one, or a Host that names neither the
// address the client connected to nor one of `host_names` ("localhost" too on loopback).
[[nodiscard]] std::optional<Response> checkRequestHeader(const Request& header, const ConnectionInfo& where,
                                                         const std::vector<std::string>& host_names);

// The answer to a plain-HTTP request on a port that serves HTTPS: checkRequestHeader's 400 when
// it fails (so an arbitrary Host is never echoed), else 308 (the method kept) to
// https://<the Host's name>:<port><the target> (a target that is not a path: "/").
[[nodiscard]] Response httpsRedirect(const Request& header, const ConnectionInfo& where,
                                     const std::vector<std::string>& host_names, unsigned short port);

// The camera a live-view upgrade of `target` asks for (docs/http-api.md "Live view"): its query's
// camera=K, a whole number 1..`cameras` (1 without the parameter); else the 400 to answer instead
// of upgrading, saying what is taken.
[[nodiscard]] std::variant<int, Response> liveViewCamera(std::string_view target, std::size_t cameras);

// What the server answers a connection that sends `bytes` and then closes its side, with the
// session's steps as functions of bytes: each request's header parsed with options.header_limit
// and checked (checkRequestHeader, Router::admit, its route's body limit), refused (400, 401,
// 403, 413, 415, 431) or its body read and answered by the router (inline), until a response
// closes the connection, the bytes end, or a WebSocket upgrade is granted (`live`: there is a
// live view of `live_cameras` cameras: its camera checked too) or refused. No response for a
// request cut short (the session closes then too). For the unit tests and the fuzzer
// (tests/fuzz/fuzz_http_request.cpp); HttpServer runs the same steps asynchronously.
[[nodiscard]] std::vector<HttpExchange> answerBytes(const Router& router, std::string_view bytes,
                                                    const HttpServerOptions& options = {}, bool live = true,
                                                    const ConnectionInfo& where = {}, std::size_t live_cameras = 1);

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
