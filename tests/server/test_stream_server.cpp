// End to end: the stream server on an ephemeral localhost port, fed by a ResultBus, against the
// client library and against raw sockets that misbehave. No timed assertions: waits are bounded
// only so that a bug fails the test instead of hanging it.
#include <gtest/gtest.h>

#include <map>

#include <sys/socket.h>
#include <sys/time.h>

#include <atomic>
#include <chrono>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include <boost/asio.hpp>

#include "client/stream_client.hpp"
#include "server/net/stream_server.hpp"
#include "tests/support/wait_for.hpp"

using namespace fima;
using namespace fima::server;
using namespace fima::protocol::stream;
using namespace std::chrono_literals;
namespace asio = boost::asio;
using tcp = asio::ip::tcp;

namespace {

using fima::testing::waitFor;

ResultPtr makeResult(std::uint64_t sequence) {
    auto r = std::make_shared<FrameResult>();
    r->stream = "cam0";
    r->sequence = sequence;
    r->frame.source_sequence = sequence + 100;
    r->frame.wall_time_ns = 1'700'000'000'000'000'000 + static_cast<std::int64_t>(sequence) * 16'000'000;
    detect::PatternDetection p;
    p.payload = "ST-042";
    p.id_top_right = 134;
    p.id_bottom_left = 479;
    p.found = detect::kTopLeftDm | detect::kTopRightAruco;
    p.read_by = detect::ReadBy::DataMatrix;
    r->detection.patterns.push_back(p);
    r->state = FrameState::Read;
    return r;
}

class StreamServerTest : public ::testing::Test {
  protected:
    void startServer(StreamServerOptions options) {
        server_ = std::make_unique<StreamServer>(io_, bus_, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0),
                                                 std::move(options));
        const auto started = server_->start();
        ASSERT_TRUE(started.ok()) << started.error().message;
        port_ = server_->localEndpoint().port();
        ASSERT_NE(port_, 0);
        for (int i = 0; i < 2; ++i)
            threads_.emplace_back([this] { io_.run(); });
    }
    void TearDown() override {
        if (server_) server_->stop();
        work_.reset();
        for (auto& t : threads_)
            t.join();
    }
    std::size_t subscribedSessions() const {
        std::size_t n = 0;
        for (const auto& s : server_->sessions())
            n += s.subscribed ? 1U : 0U;
        return n;
    }

    asio::io_context io_;
    asio::executor_work_guard<asio::io_context::executor_type> work_ = asio::make_work_guard(io_);
    ResultBus bus_;
    std::unique_ptr<StreamServer> server_;
    std::vector<std::thread> threads_;
    std::uint16_t port_ = 0;
};

// A socket that speaks raw bytes: to send what the client library never would. `from`: the local
// address to connect from (Linux's loopback takes all of 127.0.0.0/8).
class RawClient {
  public:
    explicit RawClient(std::uint16_t port, int receive_buffer = 0, const char* from = nullptr) {
        socket_.open(tcp::v4());
        if (receive_buffer > 0) socket_.set_option(asio::socket_base::receive_buffer_size(receive_buffer));
        timeval tv{5, 0}; // every blocking read ends within 5 s
        setsockopt(socket_.native_handle(), SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
        if (from != nullptr) socket_.bind(tcp::endpoint(asio::ip::make_address(from), 0));
        socket_.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
    }
    void send(const std::vector<std::uint8_t>& bytes) { asio::write(socket_, asio::buffer(bytes)); }
    void sendHelloAndSubscribe(const std::string& name) {
        Hello h;
        h.name = name;
        send(encoder_.encode(MessageType::Hello, encodePayload(h)));
        send(encoder_.encode(MessageType::Subscribe, encodePayload(Subscribe{})));
    }
    FrameEncoder& encoder() { return encoder_; }
    // The next frame; nothing at the end of the stream (or on a read timeout).
    std::optional<protocol::stream::Frame> next() {
        for (;;) {
            const auto s = decoder_.next(unread_);
            if (s == FrameDecoder::Status::Frame) return decoder_.frame();
            if (s == FrameDecoder::Status::Error) {
                ADD_FAILURE() << "the server sent a bad frame: " << decodeErrorName(decoder_.error());
                return std::nullopt;
            }
            boost::system::error_code ec;
            const std::size_t n = socket_.read_some(asio::buffer(buffer_), ec);
            if (ec) {
                closed_ = ec == asio::error::eof;
                return std::nullopt;
            }
            unread_ = std::span<const std::uint8_t>(buffer_.data(), n);
        }
    }
    // Reads to the end of the stream: the ERROR it ended with (failing the test if there was none).
    ErrorMessage expectErrorThenClose() {
        std::optional<ErrorMessage> error;
        while (auto f = next()) {
            EXPECT_FALSE(error.has_value()) << "a frame after ERROR";
            if (f->type == static_cast<std::uint8_t>(MessageType::Error)) error = decodeError(f->payload).value();
        }
        EXPECT_TRUE(closed_) << "the server did not close the connection";
        EXPECT_TRUE(error.has_value()) << "no ERROR before the close";
        return error.value_or(ErrorMessage{});
    }
    void close() { socket_.close(); }

  private:
    asio::io_context io_;
    tcp::socket socket_{io_};
    FrameEncoder encoder_;
    FrameDecoder decoder_;
    std::array<std::uint8_t, 4096> buffer_{};
    std::span<const std::uint8_t> unread_;
    bool closed_ = false;
};

StreamClientOptions clientOptions(const std::string& name) {
    StreamClientOptions o;
    o.name = name;
    return o;
}

// The server stopped: past its HEARTBEATs, the client's next event is ERROR ShuttingDown.
void expectShuttingDown(StreamClient& client) {
    auto event = client.receive();
    while (std::holds_alternative<Heartbeat>(event))
        event = client.receive();
    ASSERT_TRUE(std::holds_alternative<ClientError>(event));
    EXPECT_EQ(std::get<ClientError>(event).code, static_cast<std::uint16_t>(ErrorCode::ShuttingDown));
}

// The next RESULT the client receives (HEARTBEATs skipped); nothing on an error.
std::optional<ResultMessage> receiveResult(StreamClient& client) {
    for (;;) {
        auto event = client.receive();
        if (auto* r = std::get_if<ResultMessage>(&event)) return *r;
        if (auto* e = std::get_if<ClientError>(&event)) {
            ADD_FAILURE() << e->message;
            return std::nullopt;
        }
    }
}

// Publishes a result every `period`, each captured at its publication (sequence 0, 1, ...), until stop().
class LivePublisher {
  public:
    LivePublisher(ResultBus& bus, std::chrono::milliseconds period)
        : thread_([this, &bus, period] {
              for (std::uint64_t i = 0; running_; ++i) {
                  auto r = std::make_shared<FrameResult>(*makeResult(i));
                  r->frame.capture_time = std::chrono::steady_clock::now();
                  {
                      const std::lock_guard lock(mutex_);
                      published_.push_back(r->frame.capture_time);
                  }
                  bus.onResult(r);
                  std::this_thread::sleep_for(period);
              }
          }) {}
    ~LivePublisher() { (void)stop(); }
    LivePublisher(const LivePublisher&) = delete;
    LivePublisher& operator=(const LivePublisher&) = delete;
    LivePublisher(LivePublisher&&) = delete;
    LivePublisher& operator=(LivePublisher&&) = delete;
    // Stops and returns each result's capture time, by sequence.
    std::vector<std::chrono::steady_clock::time_point> stop() {
        running_ = false;
        if (thread_.joinable()) thread_.join();
        const std::lock_guard lock(mutex_);
        return published_;
    }

  private:
    std::atomic<bool> running_{true};
    std::mutex mutex_;
    std::vector<std::chrono::steady_clock::time_point> published_;
    std::thread thread_; // last: starts once the fields above exist
};

} // namespace

// A reader slower than the results (a few hundred bytes a second) but reading: the kernel takes a
// new frame only once a third of the send buffer has gone, which takes it longer than
// write_timeout; it is kept (losing results, counted) because its send queue keeps shrinking. One
// that stops reading altogether is closed at write_timeout.
TEST_F(StreamServerTest, AReaderThatReadsSlowlyIsKeptOneThatStopsIsClosed) {
    // The kernel takes a new frame into a full send buffer only once a third of it has left (with
    // 64 KiB asked, it keeps 128 KiB: some 43 KiB, 2.7 s of this reader's pace), longer than the
    // write timeout; the send queue itself moves whenever the reader's window opens again, which
    // with a 2 KiB receive buffer is every 15 or so frames (about 0.15 s here, measured up to 0.5 s
    // for a slower reader). So a write timeout of 1 s closes this reader unless the server counts
    // the queue's progress, and closes the reader that stopped either way.
    StreamServerOptions options;
    options.heartbeat_interval = 0ms;
    options.idle_timeout = 60s; // the readers send nothing
    options.write_timeout = 1s;
    options.send_buffer_bytes = 64 * 1024;
    startServer(options);
    RawClient slow(port_, 2048);
    slow.sendHelloAndSubscribe("slow");
    RawClient stops(port_, 2048);
    stops.sendHelloAndSubscribe("stops");
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 2; }));
    std::atomic<bool> publishing{true};
    std::thread publisher([&] {
        for (std::uint64_t i = 0; publishing; ++i) {
            bus_.onResult(makeResult(i));
            std::this_thread::sleep_for(1ms);
        }
    });
    // A frame every 10 ms while ten times as many are published, until a RESULT tells of a drop:
    // the buffers' 130 KiB of old results (some 9 s) come first.
    std::uint64_t told_dropped = 0;
    int got = 0;
    bool open = true;
    for (; got < 2500 && told_dropped == 0; ++got) {
        auto f = slow.next();
        if (!f) {
            open = false;
            break;
        }
        if (f->type == static_cast<std::uint8_t>(MessageType::Result))
            told_dropped += decodeResult(f->payload)->dropped;
        std::this_thread::sleep_for(10ms);
    }
    const bool stops_closed = waitFor([&] { return subscribedSessions() == 1; }, 30s); // the slow one stays
    publishing = false;
    publisher.join();
    EXPECT_TRUE(open) << "the slow reader was closed after " << got << " frames";
    EXPECT_GT(told_dropped, 0U) << got << " frames read";
    EXPECT_TRUE(stops_closed) << "sessions: " << subscribedSessions()
                              << " (the slow reader's and not the stopped one's)";
    EXPECT_GE(server_->stats().timeouts, 1U);
}

// A client that pauses (here 2 s, while results come every 20 ms: the queue of 64 holds 1.3 s of
// them): when it reads again, what the socket buffers held comes first, then a RESULT whose
// `dropped` tells of the gap, and from there on nothing older than max_result_age was written to
// it (the queue's backlog is dropped and counted, not sent 1.3 s late).
TEST_F(StreamServerTest, AClientThatPausedReadsRecentResultsAfterTheBuffered) {
    StreamServerOptions options;
    options.heartbeat_interval = 0ms;
    options.max_result_age = 300ms;
    startServer(options);
    RawClient client(port_, 2048);
    client.sendHelloAndSubscribe("pauses");
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 1; }));
    LivePublisher publisher(bus_, 20ms);
    std::this_thread::sleep_for(2000ms);
    const auto resumed = std::chrono::steady_clock::now();
    int before_gap = 0;
    std::optional<std::uint64_t> first_after;
    std::uint32_t told = 0;
    for (int frames = 0; !first_after && frames < 1000; ++frames) { // without the age limit: no gap in 1000
        auto f = client.next();
        if (!f) break;
        if (f->type != static_cast<std::uint8_t>(MessageType::Result)) continue;
        const auto m = decodeResult(f->payload).value();
        if (m.dropped > 0) {
            first_after = m.result.sequence;
            told = m.dropped;
        } else {
            ++before_gap;
        }
    }
    const auto published = publisher.stop();
    ASSERT_TRUE(first_after.has_value()) << "no RESULT told of a gap";
    const auto age_at_resume = resumed - published.at(*first_after);
    EXPECT_LT(age_at_resume, 300ms + 200ms)
        << "the first result after the gap was captured "
        << std::chrono::duration_cast<std::chrono::milliseconds>(age_at_resume).count() << " ms before the client "
        << "read again; " << before_gap << " buffered results before it";
    EXPECT_GT(told, 0U);
    EXPECT_LT(before_gap, 400) << "what the socket buffers held";
}

// The same pause with the client library and its max_age: the results held in the buffers are
// recognised as old on arrival (their send time on the reader's clock against the session's
// quickest) and not returned, only counted; every result it returns is recent.
TEST_F(StreamServerTest, TheClientLibraryReturnsNoResultOlderThanItsMaxAge) {
    StreamServerOptions options;
    options.max_result_age = 300ms;
    startServer(options);
    StreamClientOptions o = clientOptions("max-age");
    o.max_age = 250ms;
    StreamClient client(o);
    ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
    EXPECT_NE(client.serverHello().capabilities & kCapTiming, 0U);
    ASSERT_FALSE(client.subscribe(Subscribe{}).has_value());
    LivePublisher publisher(bus_, 20ms);
    std::vector<std::pair<std::uint32_t, std::chrono::steady_clock::time_point>> got; // sequence, when returned
    double worst_estimate = 0;
    auto readSome = [&](int n) {
        for (int k = 0; k < n;) {
            auto event = client.receive();
            if (auto* e = std::get_if<ClientError>(&event)) {
                ADD_FAILURE() << e->message;
                return;
            }
            if (auto* r = std::get_if<ResultMessage>(&event)) {
                EXPECT_TRUE(r->timing.has_value());
                if (r->timing) worst_estimate = std::max(worst_estimate, r->timing->arrival_age_ms);
                got.emplace_back(r->result.sequence, std::chrono::steady_clock::now());
                ++k;
            }
        }
    };
    readSome(10);
    std::this_thread::sleep_for(2s);
    readSome(30);
    const auto published = publisher.stop();
    std::chrono::steady_clock::duration worst{};
    for (const auto& [sequence, when] : got)
        worst = std::max(worst, when - published.at(sequence));
    EXPECT_LT(worst, 250ms + 100ms) << "a result returned "
                                    << std::chrono::duration_cast<std::chrono::milliseconds>(worst).count()
                                    << " ms after its capture";
    EXPECT_LE(worst_estimate, 250.0);
    EXPECT_GT(client.staleDropped(), 0U) << "the buffered results were returned";
}

// With max_age, a result whose age cannot be told (the reader knows no capture time for it) is not
// returned either: an unknown age is not a fresh one. Without max_age it is, with no age.
TEST_F(StreamServerTest, WithMaxAgeAResultOfUnknownAgeIsNotReturned) {
    startServer({});
    for (const bool with_max_age : {true, false}) {
        StreamClientOptions o = clientOptions("unknown-age");
        o.receive_timeout = 1s;
        if (with_max_age) o.max_age = 250ms;
        StreamClient client(o);
        ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
        ASSERT_FALSE(client.subscribe(Subscribe{}).has_value());
        std::atomic<bool> running{true};
        std::thread publisher([&] {
            for (std::uint64_t i = 0; running; ++i) {
                bus_.onResult(makeResult(i)); // no capture time: age_ms unknown
                std::this_thread::sleep_for(20ms);
            }
        });
        int results = 0;
        std::optional<ClientError> error;
        while (results < 5 && !error) {
            auto event = client.receive();
            if (auto* e = std::get_if<ClientError>(&event)) error = *e;
            if (auto* r = std::get_if<ResultMessage>(&event)) {
                ++results;
                EXPECT_TRUE(r->timing && r->timing->age_ms == fima::protocol::kAgeUnknown &&
                            r->timing->arrival_age_ms < 0);
            }
        }
        running = false;
        publisher.join();
        if (with_max_age) {
            // Results kept coming (so no HEARTBEAT), none usable: the receive times out and says why.
            EXPECT_EQ(results, 0);
            EXPECT_GT(client.staleDropped(), 0U);
            ASSERT_TRUE(error.has_value());
            EXPECT_EQ(error->failure, ClientFailure::Timeout);
            EXPECT_NE(error->message.find("older or of unknown age dropped"), std::string::npos) << error->message;
        } else {
            EXPECT_FALSE(error.has_value()) << error->message;
            EXPECT_EQ(results, 5);
            EXPECT_EQ(client.staleDropped(), 0U);
        }
    }
}

// With reconnect, a client whose reader stops gets the error once (results stopped: it can hold
// its robot), then, calling receive() on, connects and subscribes again with back-off: refused
// while nothing listens, served again as soon as a reader does, with the same subscription.
TEST_F(StreamServerTest, TheClientReconnectsWithBackOff) {
    startServer({});
    StreamClientOptions o = clientOptions("reconnects");
    o.reconnect = true;
    o.reconnect_min = 50ms;
    o.reconnect_max = 200ms;
    o.connect_timeout = o.receive_timeout = 2s;
    StreamClient client(o);
    ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(client.subscribe(Subscribe{0, kGroupIdentity}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 1; }));
    bus_.onResult(makeResult(1));
    ASSERT_TRUE(receiveResult(client).has_value());
    server_->stop();
    expectShuttingDown(client);
    ASSERT_TRUE(waitFor([&] { return server_->sessionsAlive() == 0; }));
    // Nothing listens: each receive() is one attempt, refused, the waits growing to 200 ms.
    const auto before = std::chrono::steady_clock::now();
    for (int k = 0; k < 4; ++k) {
        auto refused = client.receive();
        ASSERT_TRUE(std::holds_alternative<ClientError>(refused));
        EXPECT_EQ(std::get<ClientError>(refused).failure, ClientFailure::Connect);
    }
    EXPECT_GE(std::chrono::steady_clock::now() - before, (50ms + 100ms + 200ms + 200ms) * 8 / 10);
    // A reader on the same port again.
    server_ = std::make_unique<StreamServer>(io_, bus_, tcp::endpoint(asio::ip::make_address("127.0.0.1"), port_),
                                             StreamServerOptions{});
    ASSERT_TRUE(server_->start().ok());
    std::atomic<bool> received{false}; // the client is this thread's alone: the publisher asks this
    std::thread publisher([&] {
        for (std::uint64_t i = 2; i < 2000 && !received; ++i) {
            bus_.onResult(makeResult(i));
            std::this_thread::sleep_for(5ms);
        }
    });
    std::optional<ResultMessage> again;
    for (int k = 0; k < 50 && !again; ++k) {
        auto e = client.receive();
        if (auto* r = std::get_if<ResultMessage>(&e)) again = *r;
    }
    received = true;
    publisher.join();
    ASSERT_TRUE(again.has_value());
    EXPECT_EQ(client.reconnects(), 1U);
    EXPECT_EQ(again->groups, kGroupIdentity); // the same subscription
}

TEST_F(StreamServerTest, SixteenSubscribersGetEveryResultWhileOneThatNeverReadsLosesItsOwn) {
    StreamServerOptions options;
    options.queue_capacity = 64;
    options.send_buffer_bytes = 4096; // so that the silent client's socket fills quickly
    options.heartbeat_interval = 0ms;
    // The silent one is tested for its queue, not for the timeouts (a loaded TSan run took 13 s).
    options.write_timeout = options.idle_timeout = 120s;
    startServer(options);

    constexpr int kClients = 16;
    constexpr std::uint32_t kResults = 2000;
    constexpr std::uint32_t kBatch = 32; // below the queue capacity: the readers never fall behind by more
    std::array<std::atomic<std::uint32_t>, kClients> received{};
    std::array<std::atomic<bool>, kClients> in_order{};
    std::array<std::atomic<std::uint64_t>, kClients> dropped{};
    std::atomic<int> ready{0};
    std::vector<std::thread> readers;
    readers.reserve(kClients);
    for (int c = 0; c < kClients; ++c) {
        readers.emplace_back([&, c] {
            StreamClient client(clientOptions("reader-" + std::to_string(c)));
            if (auto e = client.connect("127.0.0.1", port_)) return ADD_FAILURE() << e->message;
            if (auto e = client.subscribe(Subscribe{})) return ADD_FAILURE() << e->message;
            ++ready;
            in_order[c] = true;
            while (received[c] < kResults) {
                auto event = client.receive();
                if (auto* e = std::get_if<ClientError>(&event)) return ADD_FAILURE() << e->message;
                if (auto* r = std::get_if<ResultMessage>(&event)) {
                    if (r->result.sequence != received[c] || r->result.payload != "ST-042") in_order[c] = false;
                    ++received[c];
                }
            }
            dropped[c] = client.droppedTotal();
        });
    }
    RawClient silent(port_, 4096);
    silent.sendHelloAndSubscribe("never-reads");
    ASSERT_TRUE(waitFor([&] { return ready == kClients && subscribedSessions() == kClients + 1; }));

    bool paced = true;
    for (std::uint32_t i = 0; i < kResults && paced; ++i) {
        bus_.onResult(makeResult(i));
        if ((i + 1) % kBatch == 0 || i + 1 == kResults) {
            paced = waitFor([&] {
                for (const auto& r : received)
                    if (r < i + 1) return false;
                return true;
            });
        }
    }
    for (auto& t : readers)
        t.join();
    ASSERT_TRUE(paced) << "the readers stopped receiving";
    for (int c = 0; c < kClients; ++c) {
        EXPECT_EQ(received[c], kResults) << c;
        EXPECT_TRUE(in_order[c]) << c;
        EXPECT_EQ(dropped[c], 0U) << c;
    }
    std::uint64_t silent_dropped = 0;
    for (const auto& s : server_->sessions()) {
        if (s.client_name == "never-reads") {
            silent_dropped = s.results_dropped;
        } else if (s.subscribed) {
            EXPECT_EQ(s.results_dropped, 0U) << s.client_name;
        }
    }
    EXPECT_GT(silent_dropped, 0U);

    // The silent client now reads: what it missed is told in the RESULTs it gets.
    std::uint64_t got = 0;
    std::uint64_t told_dropped = 0;
    std::uint32_t last = 0;
    bool increasing = true;
    while (last + 1 < kResults) {
        auto f = silent.next();
        ASSERT_TRUE(f.has_value()) << "the silent client's stream ended after " << got << " results";
        if (f->type != static_cast<std::uint8_t>(MessageType::Result)) continue;
        const auto r = decodeResult(f->payload);
        ASSERT_TRUE(r.ok());
        if (got > 0 && r->result.sequence <= last) increasing = false;
        last = r->result.sequence;
        ++got;
        told_dropped += r->dropped;
    }
    EXPECT_TRUE(increasing);
    EXPECT_EQ(got + told_dropped, kResults);
    EXPECT_GE(told_dropped, silent_dropped);
    EXPECT_EQ(server_->stats().protocol_errors, 0U);
}

TEST_F(StreamServerTest, BadFirstFramesGetTheirErrorAndTheServerKeepsServing) {
    startServer({});
    auto hello = [](std::uint8_t low, std::uint8_t high) {
        Hello h;
        h.min_version = low;
        h.max_version = high;
        return encodeFrame(static_cast<std::uint8_t>(MessageType::Hello), 0, encodePayload(h));
    };
    const std::string http = "GET / HTTP/1.1\r\nHost: reader\r\n\r\n";
    auto bad_crc = hello(1, 1);
    bad_crc.back() ^= 0xFF;
    auto huge = hello(1, 1);
    huge[11] = 0x7F; // length ~2 GB
    const std::vector<std::pair<std::vector<std::uint8_t>, ErrorCode>> cases = {
        {std::vector<std::uint8_t>(http.begin(), http.end()), ErrorCode::MalformedFrame},
        {bad_crc, ErrorCode::BadCrc},
        {std::vector<std::uint8_t>(huge.begin(), huge.begin() + 16), ErrorCode::FrameTooLarge},
        {encodeFrame(0x42, 0, {}), ErrorCode::UnknownMessageType},
        {encodeFrame(static_cast<std::uint8_t>(MessageType::Subscribe), 0, encodePayload(Subscribe{})),
         ErrorCode::UnexpectedMessage},
        {hello(3, 4), ErrorCode::UnsupportedVersion},
        {encodeFrame(static_cast<std::uint8_t>(MessageType::Hello), 0, std::vector<std::uint8_t>{1}),
         ErrorCode::MalformedFrame},
    };
    for (const auto& [bytes, code] : cases) {
        RawClient raw(port_);
        raw.send(bytes);
        const ErrorMessage e = raw.expectErrorThenClose();
        EXPECT_EQ(e.code, static_cast<std::uint16_t>(code)) << e.message;
        EXPECT_FALSE(e.message.empty());
    }
    EXPECT_EQ(server_->stats().protocol_errors, cases.size());

    StreamClient client;
    ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(client.subscribe(Subscribe{}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 1; }));
    bus_.onResult(makeResult(7));
    auto event = client.receive();
    ASSERT_TRUE(std::holds_alternative<ResultMessage>(event));
    EXPECT_EQ(std::get<ResultMessage>(event).result.sequence, 7U);
}

TEST_F(StreamServerTest, MessagesOutOfTurnAfterHelloAreRefused) {
    startServer({});
    {
        RawClient raw(port_);
        raw.sendHelloAndSubscribe("twice");
        raw.send(raw.encoder().encode(MessageType::Hello, encodePayload(Hello{})));
        EXPECT_EQ(raw.expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::UnexpectedMessage));
    }
    {
        RawClient raw(port_);
        raw.sendHelloAndSubscribe("skips-a-sequence");
        raw.send(encodeFrame(static_cast<std::uint8_t>(MessageType::Heartbeat), 7, encodePayload(Heartbeat{})));
        EXPECT_EQ(raw.expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::SequenceError));
    }
    {
        RawClient raw(port_);
        raw.sendHelloAndSubscribe("bad-interval");
        raw.send(raw.encoder().encode(MessageType::Subscribe, encodePayload(Subscribe{kMaxMinIntervalMs + 1, 0})));
        EXPECT_EQ(raw.expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::InvalidRequest));
    }
}

TEST_F(StreamServerTest, HalfAFrameThenDisconnectOrSilence) {
    StreamServerOptions options;
    options.hello_timeout = 300ms;
    startServer(options);
    const auto hello = encodeFrame(static_cast<std::uint8_t>(MessageType::Hello), 0, encodePayload(Hello{}));
    const std::vector<std::uint8_t> half(hello.begin(), hello.begin() + static_cast<std::ptrdiff_t>(hello.size() / 2));
    {
        RawClient gone(port_);
        gone.send(half);
        gone.close();
    }
    {
        RawClient stalls(port_); // half a HELLO, then nothing: the HELLO timeout ends it
        stalls.send(half);
        EXPECT_EQ(stalls.expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::Timeout));
    }
    ASSERT_TRUE(waitFor([&] { return server_->stats().active == 0; }));
    EXPECT_GE(server_->stats().timeouts, 1U);
    StreamClient client;
    EXPECT_FALSE(client.connect("127.0.0.1", port_).has_value());
}

TEST_F(StreamServerTest, HeartbeatsBothWaysKeepAnIdleSessionOpen) {
    StreamServerOptions options;
    options.heartbeat_interval = 50ms;
    options.idle_timeout = 900ms; // the client must send HEARTBEATs (every 300 ms) to stay
    startServer(options);
    StreamClient client;
    ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
    EXPECT_EQ(client.serverHello().idle_timeout_ms, 900U);
    EXPECT_EQ(client.serverHello().name, "fima-reader");
    EXPECT_NE(client.serverHello().capabilities & kCapResults, 0U);
    EXPECT_EQ(client.serverHello().capabilities & kCapCounters, 0U); // no counters source given
    ASSERT_FALSE(client.subscribe(Subscribe{}).has_value());
    int heartbeats = 0;
    while (heartbeats < 50) { // about 2.5 s: the idle timeout passes several times over
        auto event = client.receive();
        ASSERT_FALSE(std::holds_alternative<ClientError>(event)) << std::get<ClientError>(event).message;
        if (std::holds_alternative<Heartbeat>(event)) ++heartbeats;
    }
    EXPECT_EQ(server_->stats().timeouts, 0U);
}

// The first HEARTBEAT after a RESULT comes one interval after it (the timer counted from the
// last frame sent, not from its previous tick: it came at up to twice the interval), and a client
// whose HELLO says it gives up sooner gets them a third of its idle timeout apart.
TEST_F(StreamServerTest, HeartbeatsComeOneIntervalAfterTheLastFrameAndAsOftenAsTheClientNeeds) {
    StreamServerOptions options;
    options.heartbeat_interval = 400ms;
    startServer(options);
    {
        StreamClient client(clientOptions("default-client")); // idle 5 s: the server's 400 ms stays
        ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
        EXPECT_EQ(client.serverHello().heartbeat_interval_ms, 400U);
        ASSERT_FALSE(client.subscribe(Subscribe{}).has_value());
        ASSERT_TRUE(std::holds_alternative<Heartbeat>(client.receive()));
        bus_.onResult(makeResult(1)); // just after a heartbeat: the old timer waited out two periods
        ASSERT_TRUE(receiveResult(client).has_value());
        const auto after_result = std::chrono::steady_clock::now();
        ASSERT_TRUE(std::holds_alternative<Heartbeat>(client.receive()));
        const auto gap = std::chrono::steady_clock::now() - after_result;
        EXPECT_GE(gap, 350ms);
        EXPECT_LT(gap, 600ms) << "the first heartbeat after a result came "
                              << std::chrono::duration_cast<std::chrono::milliseconds>(gap).count() << " ms after it";
    }
    StreamClientOptions impatient = clientOptions("impatient");
    impatient.receive_timeout = 450ms; // its HELLO's idle_timeout_ms: it gives up after 450 ms of silence
    StreamClient client(impatient);
    ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
    EXPECT_EQ(client.serverHello().heartbeat_interval_ms, 150U);
    ASSERT_FALSE(client.subscribe(Subscribe{}).has_value());
    // A client asking for silences of 30 ms at most is not served that often: 100 ms is the floor.
    RawClient greedy(port_);
    Hello h;
    h.idle_timeout_ms = 30;
    greedy.send(greedy.encoder().encode(MessageType::Hello, encodePayload(h)));
    const auto hello = greedy.next();
    ASSERT_TRUE(hello.has_value());
    ASSERT_EQ(hello->type, static_cast<std::uint8_t>(MessageType::Hello));
    EXPECT_EQ(decodeHello(hello->payload)->heartbeat_interval_ms, 100U);
    int heartbeats = 0;
    while (heartbeats < 12) { // about 2 s, every silence shorter than the client's 450 ms
        auto event = client.receive();
        ASSERT_FALSE(std::holds_alternative<ClientError>(event)) << std::get<ClientError>(event).message;
        if (std::holds_alternative<Heartbeat>(event)) ++heartbeats;
    }
}

TEST_F(StreamServerTest, SubscriptionRateAndGroupsAreHonoured) {
    StreamServerOptions options;
    options.counters = [](int) { return protocol::ReaderCounters{5, 6, 7, 30.0, 10.0, 20.0, 99}; };
    startServer(options);
    StreamClient client;
    ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
    EXPECT_NE(client.serverHello().capabilities & kCapCounters, 0U);
    ASSERT_FALSE(client.subscribe(Subscribe{kMaxMinIntervalMs, kGroupIdentity | kGroupCounters}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 1; }));
    for (std::uint64_t i = 0; i < 5; ++i)
        bus_.onResult(makeResult(i));
    auto event = client.receive();
    ASSERT_TRUE(std::holds_alternative<ResultMessage>(event));
    const auto& r = std::get<ResultMessage>(event);
    EXPECT_EQ(r.result.sequence, 0U);
    EXPECT_EQ(r.groups, kGroupIdentity | kGroupCounters);
    EXPECT_EQ(r.result.payload, "ST-042");
    EXPECT_EQ(r.result.read_by, protocol::ReadBy::DataMatrix);
    EXPECT_EQ(r.result.frame_number, 100U);
    EXPECT_EQ(r.result.capture_time_ms, 1'700'000'000'000U);
    ASSERT_TRUE(r.counters.has_value());
    EXPECT_EQ(r.counters->uptime_s, 99U);
    // The other four fall within the hour: skipped, and counted.
    ASSERT_TRUE(waitFor([&] {
        const auto s = server_->sessions();
        return !s.empty() && s[0].results_skipped == 4;
    }));
}

// Version 2 (several cameras, docs/protocol.md): HELLO names them, RESULT says which, SUBSCRIBE
// chooses, HEARTBEAT gives each one's state; a version 1 client gets camera 1's results only.
TEST_F(StreamServerTest, VersionTwoNamesTheCamerasAndVersionOneGetsCameraOne) {
    StreamServerOptions options;
    options.cameras = {"front", "rear"};
    options.counters = [](int camera) {
        protocol::ReaderCounters c;
        c.reads = static_cast<std::uint32_t>(100 * camera); // each camera's own
        return c;
    };
    options.reader_state = [](int camera) {
        return static_cast<std::uint16_t>(camera == 1 ? kStateReady : kStateFault);
    };
    options.heartbeat_interval = 100ms;
    startServer(options);
    auto cameraResult = [](int camera, std::uint64_t sequence) {
        auto r = std::const_pointer_cast<FrameResult>(makeResult(sequence));
        r->camera_number = camera;
        r->stream = camera == 1 ? "front" : "rear";
        r->detection.patterns[0].payload = camera == 1 ? "BAY-A" : "BAY-B";
        return ResultPtr(r);
    };

    StreamClient every;  // version 2, every camera
    StreamClient second; // version 2, camera 2
    StreamClient old({.name = "v1", .max_version = 1});
    ASSERT_FALSE(every.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(second.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(old.connect("127.0.0.1", port_).has_value());
    EXPECT_EQ(every.version(), 2);
    EXPECT_EQ(every.serverHello().cameras, (std::vector<std::string>{"front", "rear"}));
    EXPECT_NE(every.serverHello().capabilities & kCapCameras, 0U);
    EXPECT_EQ(old.version(), 1);
    EXPECT_TRUE(old.serverHello().cameras.empty());
    EXPECT_EQ(old.serverHello().capabilities & kCapCameras, 0U);
    ASSERT_FALSE(every.subscribe(Subscribe{0, kAllGroups}).has_value());
    ASSERT_FALSE(second.subscribe(Subscribe{0, kAllGroups, 0x2}).has_value());
    ASSERT_FALSE(old.subscribe(Subscribe{0, kAllGroups}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 3; }));
    for (std::uint64_t i = 0; i < 3; ++i) {
        bus_.onResult(cameraResult(1, i));
        bus_.onResult(cameraResult(2, i));
    }
    auto results = [](StreamClient& c, std::size_t n) {
        std::vector<ResultMessage> got;
        while (got.size() < n) {
            auto e = c.receive();
            if (auto* r = std::get_if<ResultMessage>(&e)) got.push_back(*r);
            if (auto* err = std::get_if<ClientError>(&e)) {
                ADD_FAILURE() << err->message;
                break;
            }
        }
        return got;
    };
    std::map<int, std::vector<std::uint32_t>> by_camera;
    for (const auto& r : results(every, 6)) {
        ASSERT_TRUE(r.camera.has_value());
        by_camera[r.camera->number].push_back(r.result.sequence);
        EXPECT_EQ(r.camera->name, r.camera->number == 1 ? "front" : "rear");
        EXPECT_EQ(r.result.payload, r.camera->number == 1 ? "BAY-A" : "BAY-B");
        ASSERT_TRUE(r.counters.has_value());
        EXPECT_EQ(r.counters->reads, 100U * r.camera->number);
        ASSERT_TRUE(r.timing.has_value());
        EXPECT_EQ(r.timing->reader_state, r.camera->number == 1 ? kStateReady : kStateFault);
    }
    EXPECT_EQ(by_camera[1], (std::vector<std::uint32_t>{0, 1, 2})); // each camera in its own order
    EXPECT_EQ(by_camera[2], (std::vector<std::uint32_t>{0, 1, 2}));
    for (const auto& r : results(second, 3)) {
        ASSERT_TRUE(r.camera.has_value());
        EXPECT_EQ(r.camera->number, 2);
        EXPECT_EQ(r.result.payload, "BAY-B");
    }
    for (const auto& r : results(old, 3)) {
        EXPECT_FALSE(r.camera.has_value()); // a version 1 RESULT
        EXPECT_EQ(r.result.payload, "BAY-A");
        EXPECT_EQ(r.counters->reads, 100U);
    }
    // Each camera's state in a version 2 HEARTBEAT; none in version 1.
    auto heartbeat = [](StreamClient& c) {
        for (int i = 0; i < 50; ++i) {
            auto e = c.receive();
            if (auto* h = std::get_if<Heartbeat>(&e)) return *h;
        }
        return Heartbeat{};
    };
    const Heartbeat h2 = heartbeat(every);
    EXPECT_EQ(h2.reader_state, std::optional<std::uint16_t>(kStateReady));
    EXPECT_EQ(h2.camera_states, (std::vector<std::uint16_t>{kStateReady, kStateFault}));
    EXPECT_TRUE(heartbeat(old).camera_states.empty());

    // A second SUBSCRIBE changes the cameras for the results published from then on.
    ASSERT_FALSE(second.subscribe(Subscribe{0, kAllGroups, 0x1}).has_value());
    ASSERT_TRUE(waitFor([&] { // both version 2 clients on camera 1 now: the SUBSCRIBE was read
        int on_first = 0;
        for (const auto& s : server_->sessions())
            on_first += s.client_name == "fima-stream-client" && s.cameras == 0x1 ? 1 : 0;
        return on_first == 1;
    }));
    bus_.onResult(cameraResult(2, 3));
    bus_.onResult(cameraResult(1, 3));
    const auto switched = results(second, 1);
    ASSERT_EQ(switched.size(), 1U);
    EXPECT_EQ(switched[0].camera->number, 1);
    EXPECT_EQ(switched[0].result.sequence, 3U);

    // The client library refuses what the session cannot serve; the server refuses it too.
    EXPECT_TRUE(old.subscribe(Subscribe{0, kAllGroups, 0x2}).has_value());
    EXPECT_TRUE(every.subscribe(Subscribe{0, kAllGroups, 0x4}).has_value());
    RawClient raw(port_);
    Hello hello;
    raw.send(raw.encoder().encode(MessageType::Hello, encodePayload(hello)));
    raw.send(raw.encoder().encode(MessageType::Subscribe, encodePayload(Subscribe{0, kAllGroups, 0x4})));
    const ErrorMessage e = raw.expectErrorThenClose();
    EXPECT_EQ(e.code, static_cast<std::uint16_t>(ErrorCode::InvalidRequest)) << e.message;
    EXPECT_NE(e.message.find("camera 3, which the reader does not run (it runs 2)"), std::string::npos) << e.message;
}

TEST_F(StreamServerTest, ConnectionsBeyondTheCapAreRefusedWithTheProtocolsError) {
    StreamServerOptions options;
    options.max_connections = 2;
    startServer(options);
    StreamClient a, b, c;
    ASSERT_FALSE(a.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(b.connect("127.0.0.1", port_).has_value());
    const auto refused = c.connect("127.0.0.1", port_);
    ASSERT_TRUE(refused.has_value());
    EXPECT_EQ(refused->failure, ClientFailure::Server);
    EXPECT_EQ(refused->code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    EXPECT_EQ(server_->stats().refused, 1U);
    a.close();
    ASSERT_TRUE(waitFor([&] { return server_->stats().active == 1; }));
    EXPECT_FALSE(c.connect("127.0.0.1", port_).has_value());
}

// Admission (issue 19): connections that never say HELLO do not keep a controller out.

// The attack as found: as many silent connections as there are slots, then a controller. When
// every slot is taken, the newcomer closes the oldest connection without HELLO.
TEST_F(StreamServerTest, SilentConnectionsInEverySlotDoNotKeepAControllerOut) {
    StreamServerOptions options;
    options.hello_timeout = 60s; // the admission alone, not the deadline, makes room here
    startServer(options);
    ASSERT_EQ(options.max_connections, 32U);
    std::vector<std::unique_ptr<RawClient>> silent;
    silent.reserve(32);
    for (int k = 0; k < 32; ++k)
        silent.push_back(std::make_unique<RawClient>(port_));
    ASSERT_TRUE(waitFor([&] { return server_->stats().accepted == 32; }));
    StreamClient controller(clientOptions("amr-1"));
    ASSERT_FALSE(controller.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(controller.subscribe(Subscribe{}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 1; }));
    bus_.onResult(makeResult(3));
    auto event = receiveResult(controller);
    ASSERT_TRUE(event.has_value());
    EXPECT_EQ(event->result.sequence, 3U);
    // The oldest silent one made room, and was told why.
    EXPECT_EQ(silent.front()->expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    const auto st = server_->stats();
    EXPECT_GE(st.evicted, 1U);
    EXPECT_EQ(st.refused, 0U);
    EXPECT_LE(st.active, 32U);
}

// Beyond max_unidentified, a newcomer closes the oldest connection without HELLO that has sent
// nothing for eviction_grace (0 here), whether or not slots are free.
TEST_F(StreamServerTest, AtMostMaxUnidentifiedSilentConnectionsStay) {
    StreamServerOptions options;
    options.hello_timeout = 60s;
    options.max_unidentified = 4;
    options.eviction_grace = 0ms;
    startServer(options);
    std::vector<std::unique_ptr<RawClient>> silent;
    silent.reserve(10);
    for (int k = 0; k < 10; ++k)
        silent.push_back(std::make_unique<RawClient>(port_));
    ASSERT_TRUE(waitFor([&] { return server_->stats().accepted == 10; }));
    ASSERT_TRUE(waitFor([&] { return server_->stats().unidentified == 4; }));
    EXPECT_EQ(server_->stats().evicted, 6U);
    for (int k = 0; k < 6; ++k) // the six oldest
        EXPECT_EQ(silent[k]->expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections))
            << k;
    StreamClient controller(clientOptions("amr-1"));
    ASSERT_FALSE(controller.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(controller.subscribe(Subscribe{}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 1; }));
    bus_.onResult(makeResult(5));
    ASSERT_TRUE(receiveResult(controller).has_value());
    const auto st = server_->stats();
    EXPECT_EQ(st.evicted, 7U); // the controller's connection closed one more, before its HELLO
    EXPECT_EQ(st.unidentified, 3U);
    EXPECT_EQ(st.active, 4U);
}

TEST_F(StreamServerTest, SilentConnectionsAreClosedAtTheHelloDeadline) {
    StreamServerOptions options;
    options.hello_timeout = 200ms;
    startServer(options);
    std::vector<std::unique_ptr<RawClient>> silent;
    silent.reserve(12);
    for (int k = 0; k < 12; ++k)
        silent.push_back(std::make_unique<RawClient>(port_));
    for (auto& s : silent)
        EXPECT_EQ(s->expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::Timeout));
    ASSERT_TRUE(waitFor([&] { return server_->stats().active == 0; }));
    EXPECT_EQ(server_->stats().timeouts, 12U);
    StreamClient controller;
    EXPECT_FALSE(controller.connect("127.0.0.1", port_).has_value());
}

// Every slot identified: a newcomer is refused, and no identified client is closed for it.
TEST_F(StreamServerTest, AnIdentifiedClientIsNeverClosedToMakeRoom) {
    StreamServerOptions options;
    options.max_connections = 3;
    options.hello_timeout = 60s;
    startServer(options);
    StreamClient a(clientOptions("a")), b(clientOptions("b"));
    ASSERT_FALSE(a.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(b.connect("127.0.0.1", port_).has_value());
    std::vector<std::unique_ptr<RawClient>> silent;
    silent.reserve(5);
    for (std::uint64_t k = 0; k < 5; ++k) { // each, in the last slot, closes the one before it
        silent.push_back(std::make_unique<RawClient>(port_));
        ASSERT_TRUE(waitFor([&] { return server_->stats().accepted == 3 + k; }));
    }
    for (int k = 0; k < 4; ++k)
        EXPECT_EQ(silent[k]->expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    StreamClient c(clientOptions("c"));
    ASSERT_FALSE(c.connect("127.0.0.1", port_).has_value()); // takes the last silent one's slot
    EXPECT_EQ(silent[4]->expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    EXPECT_EQ(server_->stats().evicted, 5U);
    StreamClient d(clientOptions("d"));
    const auto refused = d.connect("127.0.0.1", port_);
    ASSERT_TRUE(refused.has_value());
    EXPECT_EQ(refused->code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    RawClient late(port_);
    EXPECT_EQ(late.expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    EXPECT_EQ(server_->stats().refused, 2U);
    for (StreamClient* client : {&a, &b, &c})
        ASSERT_FALSE(client->subscribe(Subscribe{}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 3; }));
    bus_.onResult(makeResult(9));
    for (StreamClient* client : {&a, &b, &c}) {
        const auto r = receiveResult(*client);
        ASSERT_TRUE(r.has_value());
        EXPECT_EQ(r->result.sequence, 9U);
    }
    EXPECT_EQ(server_->stats().evicted, 5U);
}

// Of the connections without HELLO, one that has sent nothing goes before one whose HELLO is on its
// way (half of it here), even a newer one.
TEST_F(StreamServerTest, AConnectionThatSpeaksIsClosedAfterOnesThatDoNot) {
    StreamServerOptions options;
    options.max_connections = 2;
    options.hello_timeout = 60s;
    startServer(options);
    FrameEncoder encoder;
    Hello hello;
    hello.name = "slow-talker";
    const auto frame = encoder.encode(MessageType::Hello, encodePayload(hello));
    const auto mid = frame.begin() + static_cast<std::ptrdiff_t>(frame.size() / 2);
    RawClient talker(port_);
    talker.send(std::vector<std::uint8_t>(frame.begin(), mid));
    ASSERT_TRUE(waitFor([&] { return server_->stats().accepted == 1; }));
    RawClient silent(port_);
    ASSERT_TRUE(waitFor([&] { return server_->stats().accepted == 2; }));
    StreamClient controller;
    ASSERT_FALSE(controller.connect("127.0.0.1", port_).has_value());
    EXPECT_EQ(silent.expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    talker.send(std::vector<std::uint8_t>(mid, frame.end()));
    const auto answer = talker.next();
    ASSERT_TRUE(answer.has_value());
    EXPECT_EQ(answer->type, static_cast<std::uint8_t>(MessageType::Hello));
    EXPECT_EQ(server_->stats().evicted, 1U);
}

// max_per_address: one host (127.0.0.2, 127.0.0.3) holds that many connections at most; beyond it
// its newcomer closes its own connection without HELLO, or is refused when all of its are
// identified; another host (127.0.0.1) gets in.
TEST_F(StreamServerTest, OneAddressCannotCrowdTheOthersOut) {
    StreamServerOptions options;
    options.max_connections = 4;
    options.max_per_address = 2;
    options.per_address_on_loopback = true;
    options.hello_timeout = 60s;
    startServer(options);
    RawClient first(port_, 0, "127.0.0.2"), second(port_, 0, "127.0.0.2");
    first.sendHelloAndSubscribe("host-2-a");
    second.sendHelloAndSubscribe("host-2-b");
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 2; }));
    RawClient third(port_, 0, "127.0.0.2");
    third.sendHelloAndSubscribe("host-2-c");
    EXPECT_EQ(third.expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    EXPECT_EQ(server_->stats().refused_per_address, 1U);
    std::vector<std::unique_ptr<RawClient>> silent;
    silent.reserve(3);
    for (std::uint64_t k = 0; k < 3; ++k) {
        silent.push_back(std::make_unique<RawClient>(port_, 0, "127.0.0.3"));
        ASSERT_TRUE(waitFor([&] { return server_->stats().accepted == 4 + k; }));
    }
    EXPECT_EQ(silent[0]->expectErrorThenClose().code, static_cast<std::uint16_t>(ErrorCode::TooManyConnections));
    EXPECT_EQ(server_->stats().evicted, 1U);
    EXPECT_EQ(server_->stats().active, 4U);
    StreamClient controller(clientOptions("host-1")); // from 127.0.0.1: every slot taken, one silent one goes
    ASSERT_FALSE(controller.connect("127.0.0.1", port_).has_value());
    ASSERT_FALSE(controller.subscribe(Subscribe{}).has_value());
    ASSERT_TRUE(waitFor([&] { return subscribedSessions() == 3; }));
    bus_.onResult(makeResult(11));
    ASSERT_TRUE(receiveResult(controller).has_value());
    for (RawClient* raw : {&first, &second}) {
        bool got = false;
        while (auto f = raw->next()) {
            if (f->type == static_cast<std::uint8_t>(MessageType::Result)) {
                got = true;
                break;
            }
        }
        EXPECT_TRUE(got);
    }
    const auto st = server_->stats();
    EXPECT_EQ(st.evicted, 2U);
    EXPECT_EQ(st.refused, 1U);
    EXPECT_EQ(st.refused_per_address, 1U);
}

TEST_F(StreamServerTest, StopEndsSessionsWithShuttingDown) {
    startServer({});
    StreamClient client;
    ASSERT_FALSE(client.connect("127.0.0.1", port_).has_value());
    ASSERT_TRUE(waitFor([&] { return server_->stats().active == 1; }));
    server_->stop();
    expectShuttingDown(client);
    StreamClient late;
    const auto e = late.connect("127.0.0.1", port_);
    ASSERT_TRUE(e.has_value());
    // Refused, or (when it reached the kernel's backlog before the acceptor's strand closed it,
    // which stop() posts) closed without a HELLO: never served.
    EXPECT_TRUE(e->failure == ClientFailure::Connect || e->failure == ClientFailure::Closed) << e->message;
}

// The stop of `fima serve` under load: the pipeline has published its last results into every
// subscriber's queue while the io_context was busy (here: held), then stop(). Every subscriber
// gets every one of them, in order, and then ShuttingDown; a rate-limited one ends on the last.
TEST_F(StreamServerTest, StopSendsEveryQueuedResultToEverySubscriberBeforeShuttingDown) {
    StreamServerOptions options;
    options.max_connections = 40;
    options.heartbeat_interval = 0ms;
    startServer(options);
    constexpr int kClients = 32;
    constexpr std::uint32_t kResults = 48; // below queue_capacity (64): nothing is dropped
    struct Seen {
        std::uint32_t results = 0;
        std::int64_t last = -1;
        bool in_order = true;
        std::uint16_t error = 0;
    };
    std::vector<Seen> seen(kClients + 1);
    std::atomic<int> subscribed{0};
    std::vector<std::thread> readers;
    for (int c = 0; c <= kClients; ++c) {
        readers.emplace_back([&, c] {
            StreamClient client(clientOptions("reader-" + std::to_string(c)));
            if (auto e = client.connect("127.0.0.1", port_)) return ADD_FAILURE() << e->message;
            // The last one asks for one result an hour.
            const Subscribe sub{c == kClients ? kMaxMinIntervalMs : 0U, kAllGroups};
            if (auto e = client.subscribe(sub)) return ADD_FAILURE() << e->message;
            ++subscribed;
            for (;;) {
                auto event = client.receive();
                if (auto* e = std::get_if<ClientError>(&event)) {
                    seen[c].error = e->code;
                    return;
                }
                if (auto* r = std::get_if<ResultMessage>(&event)) {
                    if (c < kClients && r->result.sequence != seen[c].results) seen[c].in_order = false;
                    seen[c].last = r->result.sequence;
                    ++seen[c].results;
                }
            }
        });
    }
    ASSERT_TRUE(waitFor([&] { return subscribed == kClients + 1 && subscribedSessions() == kClients + 1; }));
    // Both io threads held: the sessions send nothing while the results are published and stop()
    // is called, as in the service, whose io_context does not run while it stops.
    std::promise<void> release;
    std::shared_future<void> released = release.get_future().share();
    std::atomic<int> held{0};
    for (int i = 0; i < 2; ++i) {
        asio::post(io_, [&, released] {
            ++held;
            released.wait();
        });
    }
    ASSERT_TRUE(waitFor([&] { return held == 2; }));
    for (std::uint32_t i = 0; i < kResults; ++i)
        bus_.onResult(makeResult(i));
    server_->stop();
    release.set_value();
    for (auto& t : readers)
        t.join();
    for (int c = 0; c <= kClients; ++c) {
        EXPECT_EQ(seen[c].error, static_cast<std::uint16_t>(ErrorCode::ShuttingDown)) << c;
        EXPECT_EQ(seen[c].last, kResults - 1) << c;
        if (c < kClients) {
            EXPECT_EQ(seen[c].results, kResults) << c;
            EXPECT_TRUE(seen[c].in_order) << c;
        } else {
            EXPECT_EQ(seen[c].results, 2U) << "the first and the last";
        }
    }
    EXPECT_TRUE(waitFor([&] { return server_->sessionsAlive() == 0; }));
    EXPECT_EQ(server_->stats().results_dropped, 0U);
}

TEST(StreamClient, AClosedPortIsAConnectFailure) {
    asio::io_context io;
    tcp::acceptor probe(io, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0));
    const auto port = probe.local_endpoint().port();
    probe.close(); // nothing listens there now
    StreamClient client;
    const auto e = client.connect("127.0.0.1", port);
    ASSERT_TRUE(e.has_value());
    EXPECT_EQ(e->failure, ClientFailure::Connect);
    EXPECT_NE(e->message.find("refused"), std::string::npos) << e->message;
    EXPECT_TRUE(std::holds_alternative<ClientError>(client.receive()));
}
