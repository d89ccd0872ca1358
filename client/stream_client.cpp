#include "client/stream_client.hpp"

#include <algorithm>

#include <array>
#include <random>
#include <span>
#include <thread>

#include <boost/asio.hpp>

#include "protocol/arrival_age.hpp"

namespace fima::protocol::stream {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;

struct StreamClient::Impl {
    explicit Impl(StreamClientOptions o) : options(std::move(o)) {}

    StreamClientOptions options;
    asio::io_context io;
    tcp::socket socket{io};
    FrameDecoder decoder;
    FrameEncoder encoder;
    std::array<std::uint8_t, 4096> buffer{};
    std::span<const std::uint8_t> unread; // bytes read from the socket, not decoded yet
    bool read_in_flight = false;
    bool read_done = false;
    boost::system::error_code read_ec;
    std::size_t read_bytes = 0;
    bool open = false;
    Hello server_hello;
    std::uint8_t version = 0;
    Clock::time_point last_sent;
    std::chrono::milliseconds heartbeat_every{0};
    std::uint64_t results = 0;
    std::uint64_t dropped = 0;
    std::uint64_t stale = 0;
    ArrivalDelay delay;
    // What reconnect opens again: the last connect()'s target and subscribe()'s subscription.
    std::string host;
    std::uint16_t port = 0;
    std::optional<Subscribe> subscription;
    std::chrono::milliseconds backoff{0}; // the next wait before reconnecting (0: none yet)
    std::uint64_t reconnects = 0;
    std::minstd_rand jitter{std::random_device{}()};

    // This frame's delay beyond the session's quickest (ArrivalDelay), arriving now.
    double arrived(MonotonicMs sent_mono_ms) {
        const double now_ms = std::chrono::duration<double, std::milli>(Clock::now().time_since_epoch()).count();
        return delay.observe(sent_mono_ms, now_ms);
    }

    // Runs the io_context until `done` or `deadline`: false on the deadline (the operations stay
    // pending; fail() cancels them).
    bool runUntil(const bool& done, Clock::time_point deadline) {
        while (!done) {
            const auto now = Clock::now();
            if (now >= deadline) return false;
            if (io.stopped()) io.restart();
            io.run_for(deadline - now);
        }
        return true;
    }

    // Closes the socket and lets the cancelled handlers run, so that the next connect starts clean.
    void shutdown() {
        boost::system::error_code ignored;
        socket.shutdown(tcp::socket::shutdown_both, ignored);
        socket.close(ignored);
        io.restart();
        io.run();
        io.restart();
        open = false;
        read_in_flight = false;
        read_done = false;
        unread = {};
    }

    ClientError fail(ClientFailure failure, std::string message, std::uint16_t code = 0) {
        shutdown();
        return ClientError{failure, code, std::move(message)};
    }

    std::optional<ClientError> write(MessageType type, const std::vector<std::uint8_t>& payload,
                                     Clock::time_point deadline) {
        const std::vector<std::uint8_t> frame = encoder.encode(type, payload, version == 0 ? kVersion : version);
        bool done = false;
        boost::system::error_code ec;
        asio::async_write(socket, asio::buffer(frame), [&](const boost::system::error_code& e, std::size_t) {
            ec = e;
            done = true;
        });
        if (!runUntil(done, deadline))
            return fail(ClientFailure::Timeout,
                        "timed out sending " + std::string(messageTypeName(static_cast<std::uint8_t>(type))));
        if (ec) return fail(ClientFailure::Closed, "connection lost while sending: " + ec.message());
        last_sent = Clock::now();
        return std::nullopt;
    }

    // Tells the server why this client gives up (best effort: half a second at most), then closes.
    ClientError protocolError(ErrorCode code, const std::string& message) {
        (void)write(MessageType::Error, encodePayload(ErrorMessage{static_cast<std::uint16_t>(code), message}),
                    Clock::now() + std::chrono::milliseconds(500));
        return fail(ClientFailure::Protocol, "protocol error: " + message, static_cast<std::uint16_t>(code));
    }

    // The next whole frame, sending HEARTBEATs while waiting where the server's idle timeout needs them.
    std::variant<Frame, ClientError> readFrame(Clock::time_point deadline) {
        for (;;) {
            switch (decoder.next(unread)) {
            case FrameDecoder::Status::Frame:
                return std::move(decoder.frame());
            case FrameDecoder::Status::Error:
                return protocolError(errorCodeFor(decoder.error()), std::string(decodeErrorName(decoder.error())));
            case FrameDecoder::Status::NeedMore:
                break;
            }
            if (!read_in_flight) {
                read_in_flight = true;
                read_done = false;
                socket.async_read_some(asio::buffer(buffer), [this](const boost::system::error_code& e, std::size_t n) {
                    read_ec = e;
                    read_bytes = n;
                    read_done = true;
                });
            }
            while (!read_done) {
                auto until = deadline;
                const bool heartbeats = heartbeat_every.count() > 0 && version != 0;
                if (heartbeats) until = std::min(until, last_sent + heartbeat_every);
                if (runUntil(read_done, until)) break;
                if (Clock::now() >= deadline)
                    return fail(ClientFailure::Timeout, "no frame from the server within the timeout");
                if (auto e = write(MessageType::Heartbeat, encodePayload(Heartbeat{wallMs(), 0}), deadline)) return *e;
            }
            read_in_flight = false;
            if (read_ec) {
                if (read_ec == asio::error::eof)
                    return fail(ClientFailure::Closed, decoder.buffered() > 0
                                                           ? "the server closed the connection in the middle of a frame"
                                                           : "the server closed the connection");
                return fail(ClientFailure::Closed, "connection lost: " + read_ec.message());
            }
            unread = std::span<const std::uint8_t>(buffer.data(), read_bytes);
        }
    }

    static std::uint64_t wallMs() {
        return static_cast<std::uint64_t>(
            std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
                .count());
    }
};

StreamClient::StreamClient(StreamClientOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {}
StreamClient::~StreamClient() = default;
StreamClient::StreamClient(StreamClient&&) noexcept = default;
StreamClient& StreamClient::operator=(StreamClient&&) noexcept = default;

std::optional<ClientError> StreamClient::connect(const std::string& host, std::uint16_t port) {
    Impl& d = *impl_;
    if (d.open) d.shutdown();
    d.host = host;
    d.port = port;
    d.decoder = FrameDecoder();
    d.encoder = FrameEncoder();
    d.version = 0;
    d.results = 0;
    d.dropped = 0;
    d.stale = 0;
    d.delay.reset(); // another session: perhaps another boot of the reader, another clock origin
    const auto deadline = Clock::now() + d.options.connect_timeout;
    const std::string where = host + ":" + std::to_string(port);

    tcp::resolver resolver(d.io);
    bool done = false;
    boost::system::error_code ec;
    tcp::resolver::results_type endpoints;
    resolver.async_resolve(host, std::to_string(port),
                           [&](const boost::system::error_code& e, tcp::resolver::results_type r) {
                               ec = e;
                               endpoints = std::move(r);
                               done = true;
                           });
    if (!d.runUntil(done, deadline)) {
        resolver.cancel();
        return d.fail(ClientFailure::Timeout, "cannot resolve " + host + ": timed out");
    }
    if (ec) return d.fail(ClientFailure::Connect, "cannot resolve " + host + ": " + ec.message());

    // One endpoint after the other, each socket opened by hand: the receive buffer must be set
    // before connect (the SYN's window follows it; a window once advertised is never taken back).
    ec = asio::error::host_not_found;
    for (const auto& entry : endpoints) {
        boost::system::error_code ignored;
        d.socket.close(ignored);
        d.socket.open(entry.endpoint().protocol(), ec);
        if (ec) continue;
        if (d.options.receive_buffer_bytes > 0)
            d.socket.set_option(asio::socket_base::receive_buffer_size(d.options.receive_buffer_bytes), ignored);
        done = false;
        d.socket.async_connect(entry.endpoint(), [&](const boost::system::error_code& e) {
            ec = e;
            done = true;
        });
        if (!d.runUntil(done, deadline))
            return d.fail(ClientFailure::Timeout, "cannot connect to " + where + ": timed out");
        if (!ec) break;
    }
    if (ec) return d.fail(ClientFailure::Connect, "cannot connect to " + where + ": " + ec.message());
    d.open = true;
    d.socket.set_option(tcp::no_delay(true), ec);

    Hello hello;
    hello.max_version = std::clamp(d.options.max_version, kMinVersion, kVersion);
    hello.idle_timeout_ms = static_cast<std::uint32_t>(d.options.receive_timeout.count());
    hello.name = d.options.name;
    if (auto e = d.write(MessageType::Hello, encodePayload(hello), deadline)) return e;
    auto got = d.readFrame(deadline);
    if (auto* e = std::get_if<ClientError>(&got)) return *e;
    const Frame& f = std::get<Frame>(got);
    if (f.type == static_cast<std::uint8_t>(MessageType::Error)) {
        auto err = decodeError(f.payload);
        if (!err) return d.protocolError(ErrorCode::MalformedFrame, err.error().message);
        return d.fail(ClientFailure::Server,
                      where + " refused the session: " + std::string(errorCodeName(err->code)) + ": " + err->message,
                      err->code);
    }
    if (f.type != static_cast<std::uint8_t>(MessageType::Hello))
        return d.protocolError(ErrorCode::UnexpectedMessage,
                               std::string("expected HELLO, got ") + std::string(messageTypeName(f.type)));
    auto plain = decodeHello(f.payload);
    if (!plain) return d.protocolError(ErrorCode::MalformedFrame, plain.error().message);
    const auto agreed = negotiateVersion(hello, *plain);
    if (!agreed || *agreed != f.version)
        return d.protocolError(ErrorCode::UnsupportedVersion,
                               "the server chose version " + std::to_string(f.version) + ", this client speaks " +
                                   std::to_string(kMinVersion) + "-" + std::to_string(hello.max_version));
    auto server = decodeServerHello(f.payload, *agreed); // version 2: with its camera list
    if (!server) return d.protocolError(ErrorCode::MalformedFrame, server.error().message);
    d.server_hello = std::move(server).value();
    d.version = *agreed;
    // A third of the server's idle timeout leaves room for two late heartbeats.
    d.heartbeat_every = std::chrono::milliseconds(d.server_hello.idle_timeout_ms / 3);
    return std::nullopt;
}

std::optional<ClientError> StreamClient::subscribe(const Subscribe& subscription) {
    Impl& d = *impl_;
    if (!d.open || d.version == 0) return ClientError{ClientFailure::Usage, 0, "subscribe before connect"};
    if (subscription.min_interval_ms > kMaxMinIntervalMs)
        return ClientError{ClientFailure::Usage, 0, "min_interval_ms above 3600000"};
    Subscribe sent = subscription;
    if (d.version < 2) { // version 1 has no camera: its results are camera 1's
        if ((sent.cameras & ~1U) != 0)
            return ClientError{ClientFailure::Usage, 0,
                               "cameras other than camera 1 need protocol version 2 (this session is version 1)"};
        sent.cameras = 0;
    } else if (const std::size_t n = d.server_hello.cameras.size(); n < 32 && (sent.cameras & ~((1U << n) - 1)) != 0) {
        return ClientError{ClientFailure::Usage, 0,
                           "the reader runs " + std::to_string(n) + " camera(s): no camera above " + std::to_string(n)};
    }
    d.subscription = subscription;
    return d.write(MessageType::Subscribe, encodePayload(sent), Clock::now() + d.options.receive_timeout);
}

StreamClient::Event StreamClient::receive() {
    Impl& d = *impl_;
    if (!d.open && d.options.reconnect && !d.host.empty()) {
        // Back-off first (none before the first attempt after a loss would hammer a reader that
        // just went down), then the session again.
        d.backoff = d.backoff.count() == 0 ? d.options.reconnect_min : std::min(d.backoff * 2, d.options.reconnect_max);
        std::uniform_real_distribution<double> spread(0.8, 1.2);
        std::this_thread::sleep_for(
            std::chrono::duration<double, std::milli>(static_cast<double>(d.backoff.count()) * spread(d.jitter)));
        const auto subscription = d.subscription;
        if (auto e = connect(d.host, d.port)) return *e;
        if (subscription) {
            if (auto e = subscribe(*subscription)) return *e;
        }
        ++d.reconnects;
    }
    if (!d.open || d.version == 0) return ClientError{ClientFailure::Usage, 0, "receive before connect"};
    const auto deadline = Clock::now() + d.options.receive_timeout;
    const std::uint64_t stale_before = d.stale;
    for (;;) {
        auto got = d.readFrame(deadline);
        if (auto* e = std::get_if<ClientError>(&got)) {
            // Frames came, but none that max_age lets through: say so, not "no frame".
            if (e->failure == ClientFailure::Timeout && d.stale > stale_before) {
                e->message = "no result younger than max_age within the timeout (" +
                             std::to_string(d.stale - stale_before) + " older or of unknown age dropped)";
            }
            return *e;
        }
        const Frame& f = std::get<Frame>(got);
        if (f.version != d.version)
            return d.protocolError(ErrorCode::UnsupportedVersion, "frame of version " + std::to_string(f.version) +
                                                                      " in a version " + std::to_string(d.version) +
                                                                      " session");
        auto message = decodeMessage(f);
        if (!message) return d.protocolError(ErrorCode::MalformedFrame, message.error().message);
        if (auto* r = std::get_if<ResultMessage>(&*message)) {
            d.backoff = std::chrono::milliseconds(0); // a session that delivers: the next loss waits reconnect_min
            ++d.results;
            d.dropped += r->dropped;
            if (r->timing) {
                const double extra = d.arrived(r->timing->sent_mono_ms);
                if (r->timing->age_ms != kAgeUnknown) r->timing->arrival_age_ms = r->timing->age_ms + extra;
            }
            // With max_age, a result whose age cannot be told (no timing group, or the reader does
            // not know it) is not returned either: an unknown age is not a fresh one.
            if (d.options.max_age.count() > 0 &&
                (!r->timing || r->timing->arrival_age_ms < 0 ||
                 r->timing->arrival_age_ms > static_cast<double>(d.options.max_age.count()))) {
                ++d.stale;
                continue;
            }
            return std::move(*r);
        }
        if (auto* h = std::get_if<Heartbeat>(&*message)) {
            if (h->sent_mono_ms) (void)d.arrived(*h->sent_mono_ms);
            return *h;
        }
        if (auto* e = std::get_if<ErrorMessage>(&*message))
            return d.fail(ClientFailure::Server,
                          "the server ended the session: " + std::string(errorCodeName(e->code)) + ": " + e->message,
                          e->code);
        if (std::holds_alternative<Extension>(*message)) continue; // a newer server's extension: skipped
        return d.protocolError(ErrorCode::UnexpectedMessage,
                               std::string(messageTypeName(f.type)) + " is not sent by a server after HELLO");
    }
}

void StreamClient::close() {
    if (impl_->open) impl_->shutdown();
}
bool StreamClient::connected() const { return impl_->open; }
const Hello& StreamClient::serverHello() const { return impl_->server_hello; }
std::uint8_t StreamClient::version() const { return impl_->version; }
std::uint64_t StreamClient::resultsReceived() const { return impl_->results; }
std::uint64_t StreamClient::droppedTotal() const { return impl_->dropped; }
std::uint64_t StreamClient::staleDropped() const { return impl_->stale; }
std::uint64_t StreamClient::reconnects() const { return impl_->reconnects; }

} // namespace fima::protocol::stream
