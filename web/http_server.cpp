#include "web/http_server.hpp"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <vector>

#include <boost/asio/dispatch.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/core/detect_ssl.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>

#include "web/http_message.hpp"

namespace fima::web {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

namespace detail {

using PlainStream = beast::tcp_stream;
using TlsStream = beast::ssl_stream<beast::tcp_stream>;
template <typename Stream>
constexpr bool kOverTls = std::is_same_v<Stream, TlsStream>;

// The reader's own loopback address: a TLS proxy on the reader itself (docs/security.md) connects
// from there for every client it serves, and limits its clients itself. Other loopback addresses
// (127.0.0.2, ...) are capped as any.
bool exemptFromAddressCap(std::string_view address) { return address == "127.0.0.1" || address == "::1"; }

// What a session can be told from outside its strand: close now.
class Closable {
  public:
    Closable() = default;
    virtual ~Closable() = default;
    Closable(const Closable&) = delete;
    Closable& operator=(const Closable&) = delete;
    Closable(Closable&&) = delete;
    Closable& operator=(Closable&&) = delete;
    virtual void close() = 0;
};

struct HttpServerState : std::enable_shared_from_this<HttpServerState> {
    HttpServerState(asio::io_context& io_context, const Router& r, LiveView* l, tcp::endpoint where,
                    HttpServerOptions o)
        : io(io_context), router(r), live(l), endpoint(std::move(where)), options(std::move(o)),
          acceptor(asio::make_strand(io_context)), retry_timer(acceptor.get_executor()),
          pool(static_cast<std::size_t>(std::max(1, options.worker_threads))) {}

    void accept();
    void track(const std::shared_ptr<Closable>& session) {
        const std::lock_guard lock(mutex);
        std::erase_if(sessions, [](const std::weak_ptr<Closable>& w) { return w.expired(); });
        sessions.push_back(session);
    }

    // A connection's slot for `address`, unless the server or that address is full: null when
    // taken, else why not.
    std::optional<std::string> admitConnection(const std::string& address) {
        const std::lock_guard lock(mutex);
        if (active >= options.max_connections) return "too many connections";
        std::size_t& n = per_address[address];
        if (n >= options.max_per_address && !exemptFromAddressCap(address))
            return "too many connections from this address";
        n += 1;
        active += 1;
        return std::nullopt;
    }
    void releaseConnection(const std::string& address) {
        const std::lock_guard lock(mutex);
        if (auto it = per_address.find(address); it != per_address.end() && --it->second == 0) per_address.erase(it);
        active -= 1;
    }
    // A live-view viewer of login session `session`: null when admitted, else the refusal.
    std::optional<Response> admitViewer(const std::string& session) {
        const std::lock_guard lock(mutex);
        if (viewers >= options.max_viewers)
            return errorResponse(http::status::service_unavailable, "too many live views open on this reader");
        std::size_t& n = viewers_per_session[session];
        if (n >= options.max_viewers_per_session) {
            return errorResponse(http::status::too_many_requests, "too many live views for this session (at most " +
                                                                      std::to_string(options.max_viewers_per_session) +
                                                                      ")");
        }
        n += 1;
        viewers += 1;
        return std::nullopt;
    }
    void releaseViewer(const std::string& session) {
        const std::lock_guard lock(mutex);
        if (auto it = viewers_per_session.find(session); it != viewers_per_session.end() && --it->second == 0)
            viewers_per_session.erase(it);
        viewers -= 1;
    }
    // `bytes` of body_budget, if they fit beside what the other requests hold.
    bool reserveBody(std::size_t bytes) {
        std::size_t held = body_reserved.load();
        do {
            if (held + bytes > options.body_budget) return false;
        } while (!body_reserved.compare_exchange_weak(held, held + bytes));
        return true;
    }

    asio::io_context& io;
    const Router& router;
    LiveView* live;
    tcp::endpoint endpoint;
    const HttpServerOptions options;
    tcp::acceptor acceptor;
    asio::steady_timer retry_timer; // after a failed accept (on the acceptor's strand)
    asio::thread_pool pool;         // runs the handlers
    std::atomic<bool> stopped{false};

    mutable std::mutex mutex; // guards the fields below
    std::vector<std::weak_ptr<Closable>> sessions;
    std::map<std::string, std::size_t, std::less<>> per_address;         // open connections by client address
    std::map<std::string, std::size_t, std::less<>> viewers_per_session; // live views by session token hash
    tcp::endpoint local;
    bool started = false;

    std::atomic<std::uint64_t> connections{0}, refused{0}, requests{0}, too_large{0}, rejected{0}, timeouts{0};
    std::atomic<std::uint64_t> frames_sent{0}, frames_dropped{0};
    std::atomic<std::uint64_t> tls_failed{0}, redirected{0}; // HTTPS: failed handshakes, plain requests redirected
    std::atomic<unsigned short> port{0};                     // the bound port (the redirects name it)
    std::atomic<std::size_t> active{0}, viewers{0};          // changed under mutex, read without
    std::atomic<std::size_t> body_reserved{0};               // of body_budget
};

// A connection's place in max_connections and max_per_address, from admission to its end (an
// HTTP session's, then a WebSocket's it became).
class ConnectionSlot {
  public:
    ConnectionSlot(std::shared_ptr<HttpServerState> state, std::string address)
        : state_(std::move(state)), address_(std::move(address)) {}
    ~ConnectionSlot() { state_->releaseConnection(address_); }
    ConnectionSlot(const ConnectionSlot&) = delete;
    ConnectionSlot& operator=(const ConnectionSlot&) = delete;
    ConnectionSlot(ConnectionSlot&&) = delete;
    ConnectionSlot& operator=(ConnectionSlot&&) = delete;

  private:
    std::shared_ptr<HttpServerState> state_;
    std::string address_;
};

// A request body's share of body_budget, held until its response is made.
class BodyShare {
  public:
    BodyShare(std::shared_ptr<HttpServerState> state, std::size_t bytes) : state_(std::move(state)), bytes_(bytes) {}
    ~BodyShare() { state_->body_reserved -= bytes_; }
    BodyShare(const BodyShare&) = delete;
    BodyShare& operator=(const BodyShare&) = delete;
    BodyShare(BodyShare&&) = delete;
    BodyShare& operator=(BodyShare&&) = delete;

  private:
    std::shared_ptr<HttpServerState> state_;
    std::size_t bytes_;
};

// Headers on every response: no sniffing, no framing, only this reader's own scripts and sockets.
void secure(Response& res) {
    res.set(http::field::server, "fima-reader");
    res.set("X-Content-Type-Options", "nosniff");
    res.set("X-Frame-Options", "DENY");
    res.set("Referrer-Policy", "no-referrer");
    res.set("Content-Security-Policy",
            "default-src 'self'; img-src 'self' blob: data:; style-src 'self'; script-src 'self'; "
            "connect-src 'self'; frame-ancestors 'none'");
}

// The 413 for a request whose declared body is longer than its route takes; null when it fits.
std::optional<Response> refuseBodyLength(const boost::optional<std::uint64_t>& length, std::size_t limit) {
    if (!length || *length <= limit) return std::nullopt;
    return errorResponse(http::status::payload_too_large,
                         "the body is larger than this endpoint takes (" + std::to_string(limit) + " bytes)");
}

Response bodyTooLarge() {
    return errorResponse(http::status::payload_too_large, "the body is larger than this endpoint takes");
}

// A request that does not parse gets one line of why (400, or 431 past the header limit); null
// for a read that ended the connection instead (the client went away, or a deadline).
std::optional<Response> malformedRequest(const beast::error_code& ec) {
    if (ec.category() != beast::error_code(http::error::bad_target).category() || ec == http::error::end_of_stream ||
        ec == http::error::partial_message) {
        return std::nullopt;
    }
    const auto status =
        ec == http::error::header_limit ? http::status::request_header_fields_too_large : http::status::bad_request;
    return errorResponse(status, "malformed HTTP request: " + ec.message());
}

// What a request's header alone decides (both the server's sessions and answerBytes): null when
// its body may be read, with *limit its route's body limit and *who the session its header names
// (checked once here, not again by the handler); else the refusal to answer and close.
// *too_large tells a 413 apart.
std::optional<Response> refuseHeader(const Router& router, const http::request_parser<http::string_body>& parser,
                                     const ConnectionInfo& where, const HttpServerOptions& options, std::size_t* limit,
                                     bool* too_large, std::optional<Principal>* who) {
    const Request& header = parser.get();
    if (auto refusal = checkRequestHeader(header, where, options.host_names)) return refusal;
    if (auto refusal = router.admit(header, who)) return refusal;
    *limit = router.bodyLimit(header.method(), header.target());
    if (auto refusal = refuseBodyLength(parser.content_length(), *limit)) {
        *too_large = true;
        return refusal;
    }
    return std::nullopt;
}

// The bytes of body_budget a request whose header is `parser`'s holds while it is read and answered.
std::size_t bodyShare(const http::request_parser<http::string_body>& parser, std::size_t limit) {
    if (const auto length = parser.content_length()) return static_cast<std::size_t>(*length);
    return parser.chunked() ? limit : 0;
}

// The router's response to `req` as the session sends it: keep-alive as asked, HEAD without its body.
struct Answer {
    Response response;
    bool close = false;
    bool prepare = true; // prepare_payload() before sending (not for HEAD: its length is the GET's)
};
Answer answerRequest(const Router& router, const Request& req, const std::string& client,
                     const std::optional<Principal>& who) {
    Answer a{router.handle(req, client, &who)};
    const bool keep = req.keep_alive();
    a.response.keep_alive(keep);
    a.close = !keep;
    if (req.method() == http::verb::head) {
        a.response.content_length(a.response.body().size());
        a.response.body().clear();
        a.prepare = false;
    }
    return a;
}

// Whether a Set-Cookie value has the Secure attribute already.
bool hasSecureAttribute(std::string_view cookie) {
    for (std::size_t at = cookie.find(';'); at != std::string_view::npos; at = cookie.find(';', at + 1)) {
        std::string_view attribute = cookie.substr(at + 1);
        attribute = attribute.substr(0, attribute.find(';'));
        while (!attribute.empty() && attribute.front() == ' ')
            attribute.remove_prefix(1);
        while (!attribute.empty() && attribute.back() == ' ')
            attribute.remove_suffix(1);
        if (attribute.size() == 6 && std::equal(attribute.begin(), attribute.end(), "secure", [](char a, char b) {
                return std::tolower(static_cast<unsigned char>(a)) == b;
            }))
            return true;
    }
    return false;
}

// A response over TLS: the browser is to come back by HTTPS only for a year (HSTS; it ignores the
// header over plain HTTP, so it is sent only here), and its cookies never go out in clear text
// (Secure): handlers set cookies without knowing the transport, the session adds what it implies.
void overTls(Response& res) {
    res.set("Strict-Transport-Security", "max-age=31536000");
    std::vector<std::string> cookies;
    for (auto [it, end] = res.equal_range(http::field::set_cookie); it != end; ++it) {
        std::string c(it->value());
        if (!hasSecureAttribute(c)) c += "; Secure";
        cookies.push_back(std::move(c));
    }
    if (cookies.empty()) return;
    res.erase(http::field::set_cookie);
    for (auto& c : cookies)
        res.insert(http::field::set_cookie, c);
}

// Every response, just before it is written; `tls`: it goes over TLS.
void finishResponse(Response& res, bool close, bool prepare, bool tls = false) {
    secure(res);
    if (tls) overTls(res);
    if (close) res.keep_alive(false);
    if (prepare) res.prepare_payload();
}

// What a live view's target asks for (its camera, size, rate and region: parseLiveViewQuery), or
// the 400 that refuses it before the upgrade.
std::variant<LiveViewRequest, Response> liveViewRequest(std::string_view target, std::size_t cameras) {
    const auto q = target.find('?');
    const auto query = parseQuery(q == std::string_view::npos ? std::string_view{} : target.substr(q + 1));
    if (!query) return errorResponse(http::status::bad_request, "malformed query");
    auto asked = parseLiveViewQuery(*query, cameras);
    if (!asked) return errorResponse(http::status::bad_request, asked.error().message);
    return *asked;
}

// One WebSocket viewer of the live view, on the strand of the HTTP session it came from, over
// that session's stream (TCP, or TLS: wss).
template <typename Stream>
class WebSocketSession : public LiveViewer,
                         public Closable,
                         public std::enable_shared_from_this<WebSocketSession<Stream>> {
  public:
    // Admitted already: `slot` its connection's, `session` the login session it counts against.
    // `request`: the camera it watches, at what size, rate and region (checked: liveViewRequest).
    WebSocketSession(Stream&& stream, std::shared_ptr<HttpServerState> state, std::unique_ptr<ConnectionSlot> slot,
                     std::string session, LiveViewRequest request)
        : ws_(std::move(stream)), state_(std::move(state)), slot_(std::move(slot)), session_(std::move(session)),
          request_(request) {}
    ~WebSocketSession() override { state_->releaseViewer(session_); }
    WebSocketSession(const WebSocketSession&) = delete;
    WebSocketSession& operator=(const WebSocketSession&) = delete;
    WebSocketSession(WebSocketSession&&) = delete;
    WebSocketSession& operator=(WebSocketSession&&) = delete;

    void run(const Request& request) {
        // The server's suggested timeouts (a handshake deadline, keep-alive pings), but an idle peer
        // (one that stopped reading: it cannot answer a ping) is closed after our idle timeout, not
        // Beast's five minutes.
        auto timeouts = websocket::stream_base::timeout::suggested(beast::role_type::server);
        timeouts.idle_timeout = state_->options.websocket_idle_timeout;
        ws_.set_option(timeouts);
        ws_.read_message_max(4096); // viewers send nothing that matters; a flood is cut short
        ws_.binary(true);
        ws_.set_option(websocket::stream_base::decorator(
            [](websocket::response_type& res) { res.set(http::field::server, "fima-reader"); }));
        ws_.async_accept(request, beast::bind_front_handler(&WebSocketSession::onAccept, this->shared_from_this()));
    }

    // From the live view's thread: queue (dropping the oldest when full) and wake the writer, unless
    // the viewer has a window's worth of frames it has not acknowledged yet.
    void deliver(std::shared_ptr<const std::string> message) override {
        {
            const std::lock_guard lock(mutex_);
            if (closed_) return;
            if (queue_.size() >= state_->options.viewer_queue) {
                queue_.pop_front();
                state_->frames_dropped += 1;
            }
            queue_.push_back(std::move(message));
            if (!startWritingLocked()) return;
        }
        asio::post(ws_.get_executor(),
                   beast::bind_front_handler(&WebSocketSession::writeNext, this->shared_from_this()));
    }

    void close() override {
        asio::post(ws_.get_executor(), [self = this->shared_from_this()] {
            beast::error_code ec;
            beast::get_lowest_layer(self->ws_).socket().close(ec);
        });
    }

  private:
    void onAccept(beast::error_code ec) {
        if (ec) return;
        {
            const std::lock_guard lock(mutex_);
            open_ = true;
            if (startWritingLocked()) {
                asio::post(ws_.get_executor(),
                           beast::bind_front_handler(&WebSocketSession::writeNext, this->shared_from_this()));
            }
        }
        if (state_->live) state_->live->addViewer(this->shared_from_this(), request_);
        read();
    }

    void read() {
        ws_.async_read(buffer_, beast::bind_front_handler(&WebSocketSession::onRead, this->shared_from_this()));
    }

    void onRead(beast::error_code ec, std::size_t) {
        if (ec) {
            if (ec == beast::error::timeout) state_->timeouts += 1;
            const std::lock_guard lock(mutex_);
            closed_ = true;
            queue_.clear();
            return;
        }
        // Each message from the viewer acknowledges one frame (what it says is not looked at).
        buffer_.consume(buffer_.size());
        bool write = false;
        {
            const std::lock_guard lock(mutex_);
            if (unacknowledged_ > 0) unacknowledged_ -= 1;
            write = startWritingLocked();
        }
        if (write) writeNext();
        read();
    }

    // Whether a frame can be written now: the socket is open, a frame waits, and the viewer's window
    // (at least 1) has room. Under mutex_.
    bool canWriteLocked() const {
        return open_ && !closed_ && !queue_.empty() &&
               unacknowledged_ < std::max<std::size_t>(1, state_->options.viewer_window);
    }

    // Whether a write is to start now (and then marks it started): one can, and none is running.
    // Under mutex_.
    bool startWritingLocked() {
        if (writing_ || !canWriteLocked()) return false;
        writing_ = true;
        return true;
    }

    void writeNext() {
        std::shared_ptr<const std::string> next;
        {
            const std::lock_guard lock(mutex_);
            if (!canWriteLocked()) {
                writing_ = false;
                return;
            }
            next = std::move(queue_.front());
            queue_.pop_front();
            unacknowledged_ += 1;
        }
        current_ = std::move(next);
        ws_.async_write(asio::buffer(*current_),
                        beast::bind_front_handler(&WebSocketSession::onWrite, this->shared_from_this()));
    }

    void onWrite(beast::error_code ec, std::size_t) {
        current_.reset();
        if (ec) {
            const std::lock_guard lock(mutex_);
            closed_ = true;
            writing_ = false;
            queue_.clear();
            return;
        }
        state_->frames_sent += 1;
        writeNext();
    }

    websocket::stream<Stream> ws_;
    std::shared_ptr<HttpServerState> state_;
    std::unique_ptr<ConnectionSlot> slot_;
    std::string session_;
    const LiveViewRequest request_;
    beast::flat_buffer buffer_;
    std::shared_ptr<const std::string> current_; // being written (strand only)
    std::mutex mutex_;                           // guards the fields below (deliver runs off the strand)
    std::deque<std::shared_ptr<const std::string>> queue_;
    std::size_t unacknowledged_ = 0; // frames written that the viewer has not acknowledged
    bool writing_ = false;
    bool open_ = false;
    bool closed_ = false;
};

// What an HTTP session does with each request: serve it, or (plain HTTP on a port that serves
// HTTPS) only redirect it to HTTPS.
enum class SessionRole { Serve, RedirectToHttps };

// One connection's HTTP/1.1 requests, over TCP or TLS (its handshake first, from the bytes the
// TlsDetector read already).
template <typename Stream>
class HttpSession : public Closable, public std::enable_shared_from_this<HttpSession<Stream>> {
  public:
    // `slot`: its admission; null with `refusal` (why it was not admitted) to answer 503 and close.
    HttpSession(tcp::socket&& socket, std::shared_ptr<HttpServerState> state, ConnectionInfo where,
                std::unique_ptr<ConnectionSlot> slot, std::string refusal)
        : stream_(std::move(socket)), state_(std::move(state)), where_(std::move(where)), slot_(std::move(slot)),
          refusal_(std::move(refusal)) {}
    // From a TlsDetector: `stream` with the deadline of its first header (or handshake) running
    // already, `buffer` the bytes read from it so far.
    HttpSession(Stream&& stream, beast::flat_buffer&& buffer, std::shared_ptr<HttpServerState> state,
                ConnectionInfo where, std::unique_ptr<ConnectionSlot> slot, SessionRole role)
        : stream_(std::move(stream)), state_(std::move(state)), where_(std::move(where)), slot_(std::move(slot)),
          buffer_(std::move(buffer)), role_(role), deadline_running_(true) {}
    HttpSession(const HttpSession&) = delete;
    HttpSession& operator=(const HttpSession&) = delete;
    HttpSession(HttpSession&&) = delete;
    HttpSession& operator=(HttpSession&&) = delete;

    void run() {
        // Onto the session's strand before touching the stream.
        asio::dispatch(stream_.get_executor(),
                       beast::bind_front_handler(&HttpSession<Stream>::start, this->shared_from_this()));
    }

    void close() override {
        asio::post(stream_.get_executor(), [self = this->shared_from_this()] {
            beast::error_code ec;
            if (!self->released_) beast::get_lowest_layer(self->stream_).socket().close(ec);
        });
    }

  private:
    void start() {
        if (!slot_) {
            Response res = errorResponse(http::status::service_unavailable, refusal_);
            res.set(http::field::retry_after, "5");
            send(std::move(res), true);
            return;
        }
        if constexpr (kOverTls<Stream>) {
            // Within the deadline the connection began with (header_timeout): a client that opens
            // the connection and never completes a handshake is closed then, its slot free.
            stream_.async_handshake(asio::ssl::stream_base::server, buffer_.data(),
                                    // The default argument: Boost 1.81's ssl_stream checks the
                                    // handler against void(error_code), then calls it with the
                                    // bytes used too.
                                    [self = this->shared_from_this()](beast::error_code ec, std::size_t used = 0) {
                                        if (ec) {
                                            self->state_->tls_failed += 1;
                                            if (ec == beast::error::timeout) self->state_->timeouts += 1;
                                            return self->closeSocket();
                                        }
                                        self->buffer_.consume(used);
                                        self->readHeader();
                                    });
        } else {
            readHeader();
        }
    }

    void readHeader() {
        parser_.emplace();
        parser_->header_limit(static_cast<std::uint32_t>(state_->options.header_limit));
        // No body limit while the header is read (Beast's default, 1 MiB, would refuse a longer
        // Content-Length there): the route's limit is set once the header says which route.
        parser_->body_limit(boost::none);
        // The first header's deadline runs from the connection, through the TLS detection and
        // handshake; every later one's from the end of the previous response.
        if (!std::exchange(deadline_running_, false))
            beast::get_lowest_layer(stream_).expires_after(state_->options.header_timeout);
        http::async_read_header(stream_, buffer_, *parser_,
                                beast::bind_front_handler(&HttpSession<Stream>::onHeader, this->shared_from_this()));
    }

    void onHeader(beast::error_code ec, std::size_t) {
        if (ec == http::error::end_of_stream) return shutdown();
        if (ec) return fail(ec);
        if (role_ == SessionRole::RedirectToHttps) {
            // Its Host checked before it is echoed (never an arbitrary one); the body is not read.
            Response res = httpsRedirect(parser_->get(), where_, state_->options.host_names, state_->port);
            (res.result() == http::status::permanent_redirect ? state_->redirected : state_->rejected) += 1;
            return send(std::move(res), true);
        }
        std::size_t limit = kDefaultBodyLimit;
        bool too_large = false;
        if (auto refusal =
                refuseHeader(state_->router, *parser_, where_, state_->options, &limit, &too_large, &principal_)) {
            // Refused before reading it: the connection closes, the rest of the body unread.
            (too_large ? state_->too_large : state_->rejected) += 1;
            return send(std::move(*refusal), true);
        }
        const std::size_t share = bodyShare(*parser_, limit);
        if (share > 0) {
            if (!state_->reserveBody(share)) {
                state_->rejected += 1;
                Response res = errorResponse(http::status::service_unavailable,
                                             "the reader is receiving as much as it takes: try again shortly");
                res.set(http::field::retry_after, "1");
                return send(std::move(res), true);
            }
            body_share_ = std::make_shared<BodyShare>(state_, share);
        }
        parser_->body_limit(limit);
        beast::get_lowest_layer(stream_).expires_after(state_->options.read_timeout);
        http::async_read(stream_, buffer_, *parser_,
                         beast::bind_front_handler(&HttpSession<Stream>::onRead, this->shared_from_this()));
    }

    void onRead(beast::error_code ec, std::size_t) {
        auto share = std::move(body_share_); // released when the response is made (or now, on an error)
        if (ec == http::error::body_limit) {
            state_->too_large += 1;
            return send(bodyTooLarge(), true);
        }
        if (ec) return fail(ec);
        Request req = parser_->release();
        if (websocket::is_upgrade(req)) return upgrade(req);
        // The handler runs on the worker pool; its response comes back to this strand.
        asio::post(state_->pool, [self = this->shared_from_this(), req = std::move(req), share = std::move(share),
                                  who = std::move(principal_)]() mutable {
            Answer a = answerRequest(self->state_->router, req, self->where_.client, who);
            share.reset();
            asio::post(self->stream_.get_executor(),
                       [self, a = std::move(a)]() mutable { self->send(std::move(a.response), a.close, a.prepare); });
        });
    }

    void upgrade(const Request& req) {
        if (state_->live == nullptr) return send(errorResponse(http::status::not_found, "no live view here"), true);
        auto decision = state_->router.authorizeUpgrade(req);
        if (auto* refusal = std::get_if<Response>(&decision)) return send(std::move(*refusal), true);
        auto asked = liveViewRequest(req.target(), state_->live->cameraCount());
        if (auto* refusal = std::get_if<Response>(&asked)) return send(std::move(*refusal), true);
        const std::string session = std::get<Principal>(decision).token_hash;
        if (auto refusal = state_->admitViewer(session)) return send(std::move(*refusal), true);
        beast::get_lowest_layer(stream_).expires_never(); // the WebSocket keeps its own timeouts
        released_ = true;                                 // the stream is the WebSocket's from here
        auto ws = std::make_shared<WebSocketSession<Stream>>(std::move(stream_), state_, std::move(slot_), session,
                                                             std::get<LiveViewRequest>(std::move(asked)));
        state_->track(ws);
        ws->run(req);
    }

    void send(Response res, bool close, bool prepare = true) {
        state_->requests += 1;
        finishResponse(res, close, prepare, kOverTls<Stream>);
        response_ = std::make_shared<Response>(std::move(res));
        // A refused connection holds no slot, but its answer gets only a short while to leave.
        beast::get_lowest_layer(stream_).expires_after(
            slot_ ? state_->options.write_timeout
                  : std::min(state_->options.write_timeout, std::chrono::milliseconds(2000)));
        http::async_write(stream_, *response_,
                          [self = this->shared_from_this(), close](beast::error_code ec, std::size_t) {
                              self->response_.reset();
                              if (ec) return self->fail(ec);
                              if (close) return self->shutdown();
                              self->readHeader();
                          });
    }

    void fail(beast::error_code ec) {
        if (ec == beast::error::timeout) state_->timeouts += 1;
        // A request that does not parse gets one line of why, when the socket still takes it.
        if (auto refusal = malformedRequest(ec)) {
            if (refusal->result() == http::status::request_header_fields_too_large) state_->too_large += 1;
            return send(std::move(*refusal), true);
        }
        shutdown();
    }

    void shutdown() {
        if constexpr (kOverTls<Stream>) {
            // TLS's close_notify, within a short while (a peer that does not answer it is closed
            // all the same), so the client can tell the end from a truncation.
            beast::get_lowest_layer(stream_).expires_after(std::chrono::milliseconds(1000));
            stream_.async_shutdown([self = this->shared_from_this()](beast::error_code) { self->closeSocket(); });
        } else {
            beast::error_code ec;
            stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
            closeSocket();
        }
    }

    void closeSocket() {
        beast::error_code ec;
        beast::get_lowest_layer(stream_).socket().close(ec);
    }

    Stream stream_;
    std::shared_ptr<HttpServerState> state_;
    const ConnectionInfo where_;
    std::unique_ptr<ConnectionSlot> slot_; // null: refused at admission (or handed to a WebSocket)
    std::string refusal_;
    beast::flat_buffer buffer_;
    std::optional<http::request_parser<http::string_body>> parser_;
    std::shared_ptr<BodyShare> body_share_; // of the request being read
    std::optional<Principal> principal_;    // its session, from its header
    std::shared_ptr<Response> response_;    // being written
    SessionRole role_ = SessionRole::Serve;
    bool deadline_running_ = false; // the first header's deadline was set before this session
    bool released_ = false;         // stream_ was moved to a WebSocketSession (strand only)
};

// A new connection to a port that serves HTTPS, until its first bytes say what it speaks: a TLS
// ClientHello (its first byte 0x16) goes on as an HTTPS session, anything else as a plain one that
// only redirects to HTTPS (or refuses what does not parse). Within header_timeout of the connection,
// like every first header: a client that sends nothing is closed then.
class TlsDetector : public Closable, public std::enable_shared_from_this<TlsDetector> {
  public:
    TlsDetector(tcp::socket&& socket, std::shared_ptr<HttpServerState> state, ConnectionInfo where,
                std::unique_ptr<ConnectionSlot> slot)
        : stream_(std::move(socket)), state_(std::move(state)), where_(std::move(where)), slot_(std::move(slot)) {}

    void run() {
        asio::dispatch(stream_.get_executor(), [self = shared_from_this()] {
            self->stream_.expires_after(self->state_->options.header_timeout);
            beast::async_detect_ssl(self->stream_, self->buffer_,
                                    beast::bind_front_handler(&TlsDetector::onDetect, self));
        });
    }

    void close() override {
        asio::post(stream_.get_executor(), [self = shared_from_this()] {
            beast::error_code ec;
            if (!self->released_) self->stream_.socket().close(ec);
        });
    }

  private:
    void onDetect(beast::error_code ec, bool tls) {
        if (ec) {
            if (ec == beast::error::timeout) state_->timeouts += 1;
            beast::error_code ignored;
            stream_.socket().close(ignored);
            return;
        }
        released_ = true;
        if (tls) {
            auto session = std::make_shared<HttpSession<TlsStream>>(TlsStream(std::move(stream_), *state_->options.tls),
                                                                    std::move(buffer_), state_, where_,
                                                                    std::move(slot_), SessionRole::Serve);
            state_->track(session);
            session->run();
        } else {
            auto session = std::make_shared<HttpSession<PlainStream>>(
                std::move(stream_), std::move(buffer_), state_, where_, std::move(slot_), SessionRole::RedirectToHttps);
            state_->track(session);
            session->run();
        }
    }

    PlainStream stream_;
    std::shared_ptr<HttpServerState> state_;
    const ConnectionInfo where_;
    std::unique_ptr<ConnectionSlot> slot_;
    beast::flat_buffer buffer_;
    bool released_ = false; // stream_ went on to an HttpSession (strand only)
};

ConnectionInfo connectionInfo(const tcp::socket& socket) {
    ConnectionInfo where;
    beast::error_code ec;
    const auto peer = socket.remote_endpoint(ec);
    where.client = ec ? std::string() : peer.address().to_string();
    const auto local = socket.local_endpoint(ec);
    if (!ec) {
        where.local_address = local.address().to_string();
        where.local_is_loopback = local.address().is_loopback();
    }
    return where;
}

void HttpServerState::accept() {
    acceptor.async_accept(asio::make_strand(io), [self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
        if (self->stopped) return;
        if (ec) {
            // A full file table or the like: try again shortly rather than stop serving, without
            // spinning (a loop of failing accepts would take the CPU the pipeline needs).
            if (ec == asio::error::operation_aborted) return;
            self->retry_timer.expires_after(std::chrono::milliseconds(100));
            self->retry_timer.async_wait([self](beast::error_code e) {
                if (!e && !self->stopped) self->accept();
            });
            return;
        }
        self->connections += 1;
        ConnectionInfo where = connectionInfo(socket);
        std::unique_ptr<ConnectionSlot> slot;
        std::string refusal;
        if (auto why = self->admitConnection(where.client)) {
            self->refused += 1;
            refusal = std::move(*why);
        } else {
            slot = std::make_unique<ConnectionSlot>(self, where.client);
        }
        if (self->options.tls && !slot) {
            // A 503 in clear text would be noise to a TLS client, and a handshake to say it costs
            // the CPU the refusal saves: the connection is closed at once.
            beast::error_code ignored;
            socket.close(ignored);
        } else if (self->options.tls) {
            auto detector = std::make_shared<TlsDetector>(std::move(socket), self, std::move(where), std::move(slot));
            self->track(detector);
            detector->run();
        } else {
            auto session = std::make_shared<HttpSession<PlainStream>>(std::move(socket), self, std::move(where),
                                                                      std::move(slot), std::move(refusal));
            self->track(session);
            session->run();
        }
        self->accept();
    });
}

} // namespace detail

namespace {

// The name part of a Host header ("name", "name:port", "[v6]:port"); null when it is malformed.
std::optional<std::string_view> hostName(std::string_view host) {
    std::string_view name = host;
    std::string_view port;
    if (!host.empty() && host.front() == '[') {
        const auto close = host.find(']');
        if (close == std::string_view::npos) return std::nullopt;
        name = host.substr(1, close - 1);
        const auto rest = host.substr(close + 1);
        if (!rest.empty()) {
            if (rest.front() != ':') return std::nullopt;
            port = rest.substr(1);
        }
    } else if (const auto colon = host.rfind(':'); colon != std::string_view::npos) {
        name = host.substr(0, colon);
        port = host.substr(colon + 1);
        if (port.empty()) return std::nullopt;
    }
    if (name.empty() || port.size() > 5) return std::nullopt;
    if (!std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; })) return std::nullopt;
    return name;
}

Response badRequest(std::string_view why) { return errorResponse(http::status::bad_request, why); }

} // namespace

std::optional<Response> checkRequestHeader(const Request& header, const ConnectionInfo& where,
                                           const std::vector<std::string>& host_names) {
    // Framing (RFC 9112 6.1, 6.3): a request whose length this server and a proxy in front of it
    // could read differently is refused, never guessed at.
    const auto te = header.equal_range(http::field::transfer_encoding);
    const auto te_count = std::distance(te.first, te.second);
    if (te_count > 0) {
        if (te_count > 1 || !equalsFolded(trimOws(te.first->value()), "chunked"))
            return badRequest("unsupported Transfer-Encoding (only 'chunked' is taken)");
        if (header.count(http::field::content_length) > 0)
            return badRequest("both Transfer-Encoding and Content-Length: the request's length is ambiguous");
    }
    // Host (RFC 9112 3.2): exactly one, naming this reader.
    const auto hosts = header.equal_range(http::field::host);
    if (std::distance(hosts.first, hosts.second) != 1) return badRequest("exactly one Host header is required");
    const auto name = hostName(trimOws(hosts.first->value()));
    if (!name) return badRequest("malformed Host header");
    const bool known = equalsFolded(*name, where.local_address) ||
                       (where.local_is_loopback && equalsFolded(*name, "localhost")) ||
                       std::any_of(host_names.begin(), host_names.end(),
                                   [&](const std::string& n) { return !n.empty() && equalsFolded(*name, n); });
    if (!known) {
        return badRequest("the Host header does not name this reader (add the name to the setting "
                          "web.host_names)");
    }
    return std::nullopt;
}

Response httpsRedirect(const Request& header, const ConnectionInfo& where, const std::vector<std::string>& host_names,
                       unsigned short port) {
    if (auto refusal = checkRequestHeader(header, where, host_names)) return std::move(*refusal);
    // The name as checked above (this reader's address or one of its names), the port this
    // listener's, whatever port the Host said: nothing the client chose beyond that reaches Location.
    const std::string_view name = *hostName(trimOws(header[http::field::host]));
    const bool v6 = name.find(':') != std::string_view::npos;
    std::string target(header.target());
    if (target.empty() || target.front() != '/') target = "/"; // absolute-form or '*': to the start page
    const std::string location = "https://" + std::string(v6 ? "[" : "") + std::string(name) + (v6 ? "]" : "") + ":" +
                                 std::to_string(port) + target;
    Response res = errorResponse(http::status::permanent_redirect, "this reader serves HTTPS: " + location);
    res.set(http::field::location, location);
    return res;
}

namespace {

// The parser fed from `rest` as a socket that has sent `rest` and then closed would feed it (what
// http::read_header and http::read do), until its header (or whole message) is done.
beast::error_code feed(http::request_parser<http::string_body>& parser, std::string_view& rest, bool header_only) {
    beast::error_code ec;
    while (!(header_only ? parser.is_header_done() : parser.is_done())) {
        if (!rest.empty()) {
            const std::size_t used = parser.put(asio::buffer(rest.data(), rest.size()), ec);
            rest.remove_prefix(used);
            if (ec && ec != http::error::need_more) return ec;
            ec = {};
            if (used > 0) continue; // the parser took a part; give it the rest
        }
        // The bytes end here: the socket's end of stream.
        if (!parser.got_some()) return http::error::end_of_stream;
        parser.put_eof(ec);
        if (ec) return ec;
    }
    return ec;
}

} // namespace

std::variant<int, Response> liveViewCamera(std::string_view target, std::size_t cameras) {
    auto asked = detail::liveViewRequest(target, cameras);
    if (auto* refusal = std::get_if<Response>(&asked)) return std::move(*refusal);
    return std::get<LiveViewRequest>(asked).camera;
}

std::vector<HttpExchange> answerBytes(const Router& router, std::string_view bytes, const HttpServerOptions& options,
                                      bool live, const ConnectionInfo& where, std::size_t live_cameras) {
    std::vector<HttpExchange> out;
    const auto send = [&](Response res, bool close, bool prepare, bool head) {
        detail::finishResponse(res, close, prepare);
        out.push_back({std::move(res), head});
    };
    while (true) {
        http::request_parser<http::string_body> parser;
        parser.header_limit(static_cast<std::uint32_t>(options.header_limit));
        parser.body_limit(boost::none);
        if (auto ec = feed(parser, bytes, true)) {
            if (auto refusal = detail::malformedRequest(ec)) send(std::move(*refusal), true, true, false);
            return out;
        }
        std::size_t limit = kDefaultBodyLimit;
        bool too_large = false;
        std::optional<Principal> who;
        if (auto refusal = detail::refuseHeader(router, parser, where, options, &limit, &too_large, &who)) {
            send(std::move(*refusal), true, true, false);
            return out;
        }
        parser.body_limit(limit);
        if (auto ec = feed(parser, bytes, false)) {
            if (ec == http::error::body_limit) {
                send(detail::bodyTooLarge(), true, true, false);
            } else if (auto refusal = detail::malformedRequest(ec)) {
                send(std::move(*refusal), true, true, false);
            }
            return out;
        }
        Request req = parser.release();
        if (websocket::is_upgrade(req)) {
            if (!live) {
                send(errorResponse(http::status::not_found, "no live view here"), true, true, false);
                return out;
            }
            auto decision = router.authorizeUpgrade(req);
            if (auto* refusal = std::get_if<Response>(&decision)) {
                send(std::move(*refusal), true, true, false);
            } else if (auto camera = liveViewCamera(req.target(), live_cameras);
                       auto* bad = std::get_if<Response>(&camera)) {
                send(std::move(*bad), true, true, false);
            }
            return out; // refused, or a viewer from here on
        }
        auto a = detail::answerRequest(router, req, where.client, who);
        const bool close = a.close;
        send(std::move(a.response), a.close, a.prepare, req.method() == http::verb::head);
        if (close) return out;
    }
}

HttpServer::HttpServer(asio::io_context& io, const Router& router, LiveView* live, tcp::endpoint endpoint,
                       HttpServerOptions options)
    : state_(std::make_shared<detail::HttpServerState>(io, router, live, std::move(endpoint), std::move(options))) {}

HttpServer::~HttpServer() {
    try {
        stop();
    } catch (...) { // NOLINT(bugprone-empty-catch): a destructor must not throw; stop() only closes sockets
    }
}

Status HttpServer::start() {
    auto& s = *state_;
    {
        const std::lock_guard lock(s.mutex);
        if (s.started) return invalidArgument("web: the server was started already");
        s.started = true;
    }
    beast::error_code ec;
    const std::string where = s.endpoint.address().to_string() + ":" + std::to_string(s.endpoint.port());
    s.acceptor.open(s.endpoint.protocol(), ec);
    if (!ec) s.acceptor.set_option(asio::socket_base::reuse_address(true), ec);
    if (!ec) s.acceptor.bind(s.endpoint, ec);
    if (!ec) s.acceptor.listen(asio::socket_base::max_listen_connections, ec);
    if (ec) return ioError("web: cannot listen on " + where + ": " + ec.message());
    {
        const std::lock_guard lock(s.mutex);
        s.local = s.acceptor.local_endpoint(ec);
        s.port = s.local.port();
    }
    asio::dispatch(s.acceptor.get_executor(), [state = state_] { state->accept(); });
    return Done{};
}

void HttpServer::stop() {
    auto& s = *state_;
    if (s.stopped.exchange(true)) return;
    asio::dispatch(s.acceptor.get_executor(), [state = state_] {
        beast::error_code ec;
        state->acceptor.close(ec);
        state->retry_timer.cancel();
    });
    std::vector<std::weak_ptr<detail::Closable>> sessions;
    {
        const std::lock_guard lock(s.mutex);
        sessions.swap(s.sessions);
    }
    for (const auto& w : sessions) {
        if (auto session = w.lock()) session->close();
    }
    s.pool.join(); // handlers in flight finish; their responses go nowhere once the sockets close
}

tcp::endpoint HttpServer::localEndpoint() const {
    const std::lock_guard lock(state_->mutex);
    return state_->local;
}

HttpServerStats HttpServer::stats() const {
    const auto& s = *state_;
    HttpServerStats out;
    out.connections = s.connections;
    out.refused = s.refused;
    out.requests = s.requests;
    out.too_large = s.too_large;
    out.rejected = s.rejected;
    out.timeouts = s.timeouts;
    out.frames_sent = s.frames_sent;
    out.frames_dropped = s.frames_dropped;
    out.active = s.active;
    out.viewers = s.viewers;
    out.tls_failed = s.tls_failed;
    out.redirected = s.redirected;
    return out;
}

} // namespace fima::web
